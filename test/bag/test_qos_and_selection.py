"""rosbag2's QoS adaptation rules and topic selection, as the recorder and player apply them."""
import pytest

from support.bags import ros_or_skip


def _offer(reliability="reliable", durability="volatile", **kw):
    from hexo_motion.bag.qos import qos_dict

    return qos_dict(reliability=reliability, durability=durability, **kw)


@pytest.mark.parametrize("offers, reliability, durability", [
    ([_offer()], "RELIABLE", "VOLATILE"),
    ([_offer(), _offer("best_effort")], "BEST_EFFORT", "VOLATILE"),          # mixed -> best effort
    ([_offer(durability="transient_local")] * 2, "RELIABLE", "TRANSIENT_LOCAL"),  # all latched
    ([_offer(durability="transient_local"), _offer()], "RELIABLE", "VOLATILE"),
    ([], "BEST_EFFORT", "VOLATILE"),
])
def test_recording_subscription_matches_every_publisher(offers, reliability, durability):
    ros_or_skip()
    from hexo_motion.bag.qos import subscription_qos_for_offers

    qos = subscription_qos_for_offers(offers, depth=123)
    assert (qos.reliability.name, qos.durability.name, qos.depth) == (reliability, durability, 123)


def test_player_offers_the_recorded_profile_or_the_default_when_mixed():
    ros_or_skip()
    from rclpy.duration import Duration

    from hexo_motion.bag.qos import publisher_qos_for_recorded

    latched = publisher_qos_for_recorded([_offer("best_effort", "transient_local", depth=50,
                                                 deadline=(0, 20_000_000))] * 2)
    assert (latched.reliability.name, latched.durability.name, latched.depth) == (
        "BEST_EFFORT", "TRANSIENT_LOCAL", 50)
    assert latched.deadline == Duration(nanoseconds=20_000_000)
    mixed = publisher_qos_for_recorded([_offer("best_effort"), _offer()])
    assert (mixed.reliability.name, mixed.durability.name, mixed.depth) == ("RELIABLE", "VOLATILE", 10)
    # Jazzy reports a remote publisher's history as unknown/0: the player keeps a keep_last 10 queue.
    unknown = publisher_qos_for_recorded([_offer(history="unknown", depth=0)])
    assert (unknown.history.name, unknown.depth) == ("KEEP_LAST", 10)


def test_topic_selection_like_ros2_bag_record():
    ros_or_skip()
    from hexo_motion.nodes.recorder_node import TopicSelector

    everything = TopicSelector()
    assert everything("/joint_states") and everything("/rosout")
    assert not everything("/_hidden/x") and not everything("/a/_b")
    assert TopicSelector(include_hidden=True)("/_hidden/x")
    chosen = TopicSelector(topics=["/a"], regex=r"/hexo/.*", exclude=r".*/debug",
                           exclude_topics=["/hexo/skip"])
    assert chosen("/a") and chosen("/hexo/reference")
    assert not chosen("/b")                       # neither listed nor matching
    assert not chosen("/hexo/x/debug")            # exclusion wins over the regex
    assert not chosen("/hexo/skip")
    assert not TopicSelector(regex=r"/hexo")("/hexo/reference")  # full match, like rosbag2

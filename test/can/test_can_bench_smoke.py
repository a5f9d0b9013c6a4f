"""hexo-can-bench runs end to end (tiny durations; it prints figures, nothing is timed here)."""
from hexo_can_bridge.bench import frame_mix, main
from hexo_can_bridge.protocol import Protocol


def test_frame_mix_follows_the_dbc_rates():
    proto = Protocol.load()
    frames = frame_mix(proto, 0.1)
    by_id = {}
    for m in frames:
        by_id[m.arbitration_id] = by_id.get(m.arbitration_id, 0) + 1
    for spec in proto.received_frames():
        assert by_id.get(spec.frame_id, 0) == round(0.1 / spec.cycle_time_s), spec.name
    assert all(a.timestamp <= b.timestamp for a, b in zip(frames, frames[1:]))


def test_bench_prints_its_figures(capsys):
    assert main(["--seconds", "0.05", "--latency-seconds", "0.1"]) == 0
    out = capsys.readouterr().out
    assert "frames/s" in out and "p50=" in out and "p99=" in out

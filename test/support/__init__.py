"""The tests' shared helpers, one package: `from support.<module> import ...` in any test folder.

test/ is on sys.path because test/conftest.py is a rootdir conftest outside any package (pytest's
default "prepend" import mode puts its folder first), so `support` is importable from every test
file and conftest; test folders themselves are not packages (except test/integration), which is
why their helpers live here and not next to the tests.

    gait_data     where the real gait data is (GAIT_DATA, gait_file(): skips when absent)
    live_model    the ProMP learned from the simulator's training wearers (training_model_file)
    listener      the one ROS listener node of the tests (Listener, RELIABLE, SENSOR_DATA)
    bags          bag tests: deterministic/random messages, to_plain/assert_same, ros_or_skip,
                  node_cmd/start of the bag nodes
    walks         synthetic offline walks with known cycles (synthetic_walk)
    control_bags  synthetic closed-loop stage bags with known answers (the control report tests)
    view_bags     a small synthetic session bag for the bag view tests
    browser       headless Debian Chromium for the browser tests (chrome, save_screenshot)
    ws_client     an independent Foxglove WebSocket client (FoxgloveClient, decoder)

test/vcan/ keeps its own CAN helpers (test/vcan/vcanutil.py, on sys.path through
test/vcan/conftest.py): those tests run inside a VM. Their in-process ROS nodes are subclasses of
listener.Listener. test/hexo_live_model.py only keeps test/vcan's old import name.
"""

"""Pure parts of the live mode (no DDS): the camera sim's fault schedule, the shared diagnostics
plumbing, and the graph gm-live builds."""
import pytest
import yaml

from gm_estimator.diagnostics import REPEAT_LOG_EVERY, Diagnostics, RateMeter
from gm_eval.camera_sim import delivery_schedule, epoch_frame_index, parse_subscriber_counts, stamp_of_index
from gm_eval.graph import load_graph
from gm_eval.live import LIVE_ESTIMATOR, LiveError, build_live_graph, graph_yaml, main as live_main


def test_schedule_without_faults_is_the_stream_in_order():
    assert list(delivery_schedule(5)) == [(j, float(j), False) for j in range(5)]


def test_schedule_swaps_every_nth_frame_with_the_next():
    order = list(delivery_schedule(7, swap_every=3))
    assert [p for p, _, _ in order] == [0, 1, 3, 2, 4, 6, 5]
    assert [p for p, _, s in order if s] == [2, 5]


def test_burst_holds_frames_back_then_delivers_them_ten_times_faster():
    order = list(delivery_schedule(10, burst_at=3, burst_frames=4, burst_factor=10.0))
    assert [p for p, _, _ in order] == list(range(10))
    due = dict((p, d) for p, d, _ in order)
    assert due[2] == 2.0 and due[7] == 7.0
    assert [due[p] for p in (3, 4, 5, 6)] == pytest.approx([6.0, 6.1, 6.2, 6.3])
    dues = [d for _, d, _ in order]
    assert dues == sorted(dues)


def test_epoch_index_round_trips_through_the_stamp():
    for k in (0, 1, 53918374233, 53918374234 + 7):
        assert epoch_frame_index(stamp_of_index(k, 30.0), 30.0) == k


class _Logger:
    def __init__(self):
        self.warnings, self.infos = [], []

    def warning(self, text):
        self.warnings.append(text)

    def info(self, text):
        self.infos.append(text)


class _FakeNode:
    """Just what Diagnostics uses of an rclpy Node."""

    def __init__(self):
        self.logger, self.published, self.timers = _Logger(), [], []
        self.context = type("Ctx", (), {"ok": lambda self: True})()

    def create_publisher(self, cls, topic, depth):
        node = self
        return type("Pub", (), {"publish": lambda self, m: node.published.append(m)})()

    def create_timer(self, period, fn):
        self.timers.append((period, fn))

    def get_logger(self):
        return self.logger

    def get_name(self):
        return "fake_node"

    def get_clock(self):
        from builtin_interfaces.msg import Time

        return type("Clock", (), {"now": lambda self: type("Now", (), {"to_msg": lambda self: Time()})()})()


def test_degradations_are_counted_and_logged_once_per_kind():
    node = _FakeNode()
    d = Diagnostics(node, "gm_test", period_s=1.0, log_period_s=5.0)
    assert [p for p, _ in node.timers] == [1.0, 5.0]
    for _ in range(REPEAT_LOG_EVERY + 5):
        d.degrade("late_frame", "frame 3 after 5")
    d.degrade("nan", "x", n=4)
    assert d.degraded("late_frame") == REPEAT_LOG_EVERY + 5 and d.degraded("nan") == 4
    late = [w for w in node.logger.warnings if "late_frame" in w]
    assert len(late) == 2 and "logged once" in late[0] and f"{REPEAT_LOG_EVERY} so far" in late[1]
    snap = d.snapshot()
    assert snap["degraded.late_frame"] == REPEAT_LOG_EVERY + 5 and snap["degraded.nan"] == 4


def test_status_level_counters_rates_gauges_and_conditions():
    from diagnostic_msgs.msg import DiagnosticStatus

    node = _FakeNode()
    d = Diagnostics(node, "gm_test", status_keys=("frames_hz", "queue"))
    assert d.level_and_message() == (DiagnosticStatus.OK, "ok")
    for _ in range(10):
        d.tick("frames")
    d.gauge("queue", lambda: 7)
    d.set("last_ms", 12.5)
    snap = d.snapshot()
    assert snap["frames"] == 10 and snap["queue"] == 7 and snap["last_ms"] == 12.5
    assert snap["frames_hz"] == pytest.approx(10 / 5.0)
    d.set_condition("odometry", "odometry absent: cVAE-only")
    level, msg = d.level_and_message()
    assert level == DiagnosticStatus.WARN and "cVAE-only" in msg
    line = d.status_line()
    assert line.startswith("status WARN") and "queue 7" in line and "condition.odometry" in line
    d.set_condition("odometry", None)
    assert d.level_and_message()[0] == DiagnosticStatus.OK
    d.publish()
    (arr,) = node.published
    (st,) = arr.status
    assert st.name == "fake_node" and st.hardware_id == "gm_test"
    assert {kv.key: kv.value for kv in st.values}["frames"] == "10"


def test_rate_meter_forgets_old_events():
    r = RateMeter(window_s=2.0)
    r.tick(4, now=100.0)
    assert r.rate(now=101.0) == 2.0
    assert r.rate(now=103.0) == 0.0 and r.total == 4


def test_subscriber_counts_parse_topic_equals_count_and_refuse_anything_else():
    assert parse_subscriber_counts(["/gt/body=2", "/gt/camera_pose"]) == {"/gt/body": 2, "/gt/camera_pose": 1}
    for bad in ("gt/body=2", "/gt/body=two", "/gt/body=-1"):
        with pytest.raises(ValueError, match="wait_for_subscriptions"):
            parse_subscriber_counts([bad])


def test_live_graph_uses_epoch_indices_and_the_live_estimator_settings(tmp_path):
    spec = build_live_graph(camera_sim="bags/sample", detector="simulated", sim_output="compressed",
                            record=str(tmp_path / "out"))
    nodes = {n.name: n for n in spec.nodes}
    assert list(nodes) == ["gm_recorder", "simulated_detector", "gm_odometry", "gm_estimator", "gm_camera_sim"]
    assert nodes["gm_odometry"].params["frame_index_source"] == "epoch"
    assert nodes["gm_odometry"].params["image_reliability"] == "best_effort"
    assert all(nodes["gm_estimator"].params[k] == v for k, v in LIVE_ESTIMATOR.items())
    assert nodes["gm_camera_sim"].params["ground_truth"] and spec.exit_when == ["gm_camera_sim"]
    assert "/gt/body" in nodes["gm_recorder"].params["topics"]
    # the recorder must hear ground truth from the first frame: the sim waits for it and the detector
    assert nodes["gm_camera_sim"].params["wait_for_subscriptions"] == ["/gt/body=2", "/gt/camera_pose=2"]
    assert nodes["gm_camera_sim"].params["wait_for_image_subscriber"]  # the odometry reads the images
    no_odometry = {n.name: n for n in build_live_graph(camera_sim="bags/sample", detector="simulated",
                                                       use_odometry=False).nodes}
    assert "gm_odometry" not in no_odometry  # nothing reads the images: the sim must not wait for a reader
    assert no_odometry["gm_camera_sim"].params["wait_for_image_subscriber"] is False
    unrecorded = {n.name: n for n in build_live_graph(camera_sim="bags/sample", detector="simulated").nodes}
    assert unrecorded["gm_camera_sim"].params["wait_for_subscriptions"] == ["/gt/body=1", "/gt/camera_pose=1"]
    # gm-graph can run what gm-live builds, with the same overrides
    again = load_graph(yaml.safe_load(graph_yaml(spec)), ["gm_estimator.window_frames=30"])
    assert {n.name: n for n in again.nodes}["gm_estimator"].params["window_frames"] == 30
    live = build_live_graph(image_topic="/cam/image_raw")
    det = {n.name: n for n in live.nodes}["pose_detector"]
    assert det.params["mode"] == "live" and det.params["image_topic"] == "/cam/image_raw"
    assert det.params["frame_index_source"] == "epoch" and live.exit_when == []
    with pytest.raises(LiveError, match="camera-sim"):
        build_live_graph(detector="simulated")


def test_gm_live_dump_graph_writes_a_gm_graph_file(tmp_path):
    out = tmp_path / "live.yaml"
    assert live_main(["--image-topic", "/x/image_raw", "--set", "gm_estimator.max_lag_s=0.5",
                      "--dump-graph", str(out)]) == 0
    spec = load_graph(str(out))
    est = {n.name: n for n in spec.nodes}["gm_estimator"]
    assert est.params["max_lag_s"] == 0.5 and est.params["provisional_estimates"] is True


def test_gm_graph_live_is_gm_live(tmp_path):
    """Issue 10's spelling `gm-graph --live --image-topic ...` builds the same live graph as gm-live."""
    from gm_eval.graph import main as graph_main
    out = tmp_path / "live.yaml"
    assert graph_main(["--live", "--image-topic", "/y/image_raw", "--dump-graph", str(out)]) == 0
    spec = load_graph(str(out))
    names = [n.name for n in spec.nodes]
    assert names[:3] == ["pose_detector", "gm_odometry", "gm_estimator"], names
    assert {n.name: n for n in spec.nodes}["pose_detector"].params["image_topic"] == "/y/image_raw"

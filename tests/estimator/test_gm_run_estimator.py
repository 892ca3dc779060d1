"""gm-run with an estimator variant end to end: a generated PFST-style bag through the simulated
detector, odometry and the estimator over DDS, recorded, read back and scored (thesis 5.6.1)."""
import json
import subprocess
import sys

import pytest

from gm_detect.bag import BagReader
from ..rosproc import fresh_domain_env, synth_bag

FAST = ["--set", "window_frames=20", "--set", "stride_frames=10", "--set", "iterations=8",
        "--set", "refine_iterations=2", "--set", "max_refinements=1", "--set", "flush_idle_s=1.0"]


@pytest.fixture(scope="module")
def tiny_bag(tmp_path_factory):
    return synth_bag(tmp_path_factory.mktemp("bag") / "tiny", "follow-fast", 1.2)


@pytest.fixture(scope="module")
def complete_run(tiny_bag, tmp_path_factory):
    tmp_path = tmp_path_factory.mktemp("run")
    out = tmp_path / "run"
    r = subprocess.run([sys.executable, "-m", "gm_eval.run", "--bag", str(tiny_bag), "--out", str(out),
                        "--variant", "complete", "--json", str(tmp_path / "s.json"), *FAST],
                       capture_output=True, text=True, timeout=600, env=fresh_domain_env())
    assert r.returncode == 0, r.stderr[-3000:]
    return out, json.loads((tmp_path / "s.json").read_text())


def test_gm_run_complete_estimates_and_scores_every_frame(tiny_bag, complete_run):
    out, summary = complete_run
    with BagReader(tiny_bag) as b:
        n = b.topics()["/camera/image/compressed"].count
    assert summary["estimates_final"] == n and summary["variant"] == "complete"
    s = summary["scores"]
    assert all(s[k] is not None and s[k] >= 0 for k in ("subject_mean_position_error_mm",
                                                           "camera_path_position_error_mm", "fov_error_deg",
                                                           "root_relative_mpjpe_mm")), s
    with BagReader(out) as b:
        topics = b.topics()
        assert topics["/estimator/global"].count >= n
        assert topics["/estimator/bias_target"].count >= 1 and topics["/odometry/biased"].count >= 1
    # a second library reads the same bag
    from mcap.reader import make_reader
    mcap = next(out.glob("*.mcap"))
    with open(mcap, "rb") as f:
        chans = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert "/estimator/global" in chans


def test_gm_run_refuses_fixed_ground_with_z_traversal_weights(tiny_bag, tmp_path):
    from gm_estimator.cvae.rollout import DEFAULT_WEIGHTS
    r = subprocess.run([sys.executable, "-m", "gm_eval.run", "--bag", str(tiny_bag), "--out", str(tmp_path / "o"),
                        "--variant", "fixed_ground", "--set", f"weights={DEFAULT_WEIGHTS}"],
                       capture_output=True, text=True, timeout=120, env=fresh_domain_env())
    assert r.returncode == 2 and "fixed-ground" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def _offline(bag, run, out):
    return subprocess.run([sys.executable, "-m", "gm_eval.offline", "--bag", str(bag), "--detections", str(run),
                           "--out", str(out), "--variant", "complete", "--no-progress", *FAST[:-2]],
                          capture_output=True, text=True, timeout=600)


def test_offline_estimator_is_deterministic_and_scored_like_gm_run(tiny_bag, complete_run, tmp_path):
    """gm-estimate: the same cores without ROS; for fixed inputs the result does not depend on timing."""
    from gm_eval.score import load_estimate, load_ground_truth, score_run
    run, _ = complete_run
    a, b = _offline(tiny_bag, run, tmp_path / "a"), _offline(tiny_bag, run, tmp_path / "b")
    assert a.returncode == 0 and b.returncode == 0, a.stderr[-2000:]
    sa, sb = json.loads(a.stdout), json.loads(b.stdout)
    assert sa["scores"] == sb["scores"]
    res = score_run(load_ground_truth(tiny_bag), load_estimate(tmp_path / "a"))
    assert res.frames_scored == sa["frames"] > 0
    assert abs(res.subject_mean_position_error_mm - sa["scores"]["subject_mean_position_error_mm"]) < 1e-6


def test_gm_run_lets_replayed_frames_wait_for_their_odometry(tiny_bag, tmp_path):
    """In a replay every frame's delta comes: a frame must wait for it, not go on without it because the
    odometry started slowly (the node's 2 s default is for live streams); a user's --set still wins."""
    from gm_eval.run import build_graph
    est = lambda spec: next(n for n in spec.nodes if n.name == "gm_estimator").params
    assert est(build_graph(str(tiny_bag), str(tmp_path / "a"), "complete", "auto"))["delta_wait_s"] >= 10
    assert est(build_graph(str(tiny_bag), str(tmp_path / "b"), "complete", "auto", {"delta_wait_s": 1.5}))[
        "delta_wait_s"] == 1.5


def _subscribers(spec, topic):
    """Subscriptions to `topic` in a gm-run graph: the recorder's, the estimator's inputs, the player's pace."""
    by_name = {n.name: n.params for n in spec.nodes}
    n = int(topic in by_name["gm_recorder"]["topics"]) + int(topic in by_name["gm_player"].get("pace_topics", []))
    est = by_name.get("gm_estimator")
    if est is not None:
        from gm_estimator.estimator.config import VARIANTS
        inputs = {"/detections/keypoints2d", "/detections/pose3d"}
        if VARIANTS[est["variant"]]["use_odometry"]:
            inputs.add("/odometry/delta")
        n += int(topic in inputs)
    return n


@pytest.mark.parametrize("variant", ["odometry", "cvae", "complete"])
def test_gm_run_nodes_start_only_when_every_subscriber_of_their_output_listens(tiny_bag, tmp_path, variant):
    """The odometry's deltas also pace the player: a wait that counted only the recorder and estimator let the
    odometry start before the recorder matched, and OUT lost the first deltas (17 of 61 frames in one CI run)."""
    from gm_eval.run import build_graph
    spec = build_graph(str(tiny_bag), str(tmp_path / "out"), variant, "auto")
    nodes = {n.name: n.params for n in spec.nodes}
    assert nodes["gm_simulated_detector"]["wait_for_downstream"] == _subscribers(spec, "/detections/keypoints2d")
    if "gm_odometry" in nodes:
        assert nodes["gm_odometry"]["wait_for_downstream"] == _subscribers(spec, "/odometry/delta")
    assert ("gm_odometry" in nodes) == (variant != "cvae")


@pytest.mark.parametrize("variant,mode", [("cvae", "cvae"), ("complete", "cvae"), (None, "static_unknown")])
def test_gm_run_plays_the_images_only_where_a_node_reads_them(tiny_bag, tmp_path, variant, mode):
    """The player waits for a subscriber on every topic it plays. With the simulated detector (which reads ground
    truth) only the odometry reads the images: without it they are not played, or every such run waited the
    player's whole 60 s; the ground-truth body, one per frame, paces the player then."""
    from gm_eval.run import build_graph
    spec = build_graph(str(tiny_bag), str(tmp_path / "out"), variant, "auto", mode=mode)
    nodes = {n.name: n.params for n in spec.nodes}
    player = nodes["gm_player"]
    reads_images = "gm_odometry" in nodes
    assert ("/camera/image/compressed" in player["topics"]) == reads_images
    assert player["pace_source"] == ("/camera/image/compressed" if reads_images else "/gt/body")
    assert player["pace_source"] in player["topics"]


def test_offline_estimator_refuses_an_unknown_or_bad_odometry_setting(tiny_bag, complete_run, tmp_path):
    """gm-estimate --odometry-set takes the odometry's wide-rotation parameters (twelfth session) and nothing
    else; a bad value is refused before any work, with one line naming it."""
    run, _ = complete_run
    for item, says in (("nfeatures=100", "not settable"), ("rotation_span=0", "rotation_span")):
        r = subprocess.run([sys.executable, "-m", "gm_eval.offline", "--bag", str(tiny_bag), "--detections", str(run),
                            "--out", str(tmp_path / item.split("=")[0]), "--odometry-set", item],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2 and says in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not (tmp_path / item.split("=")[0]).exists()


def test_offline_estimator_starts_its_first_window_from_the_whole_bag_focal(tiny_bag, complete_run):
    """A recorded bag is there as a whole: gm-estimate self-calibrates the focal over all of its frames
    before the first window, which starts from it (without optimisation steps it keeps it exactly)."""
    from gm_estimator.estimator.config import EstimatorConfig
    from gm_eval.offline import estimate_bag, whole_bag_focal
    run, _ = complete_run
    fe = whole_bag_focal(str(tiny_bag), progress=False)
    assert fe is not None, "the 36-frame bag self-calibrates"
    cfg = EstimatorConfig.for_variant("complete", window_frames=20, stride_frames=10, iterations=0,
                                      refine_iterations=0, max_refinements=0)
    res = estimate_bag(str(tiny_bag), str(run), cfg, progress=False)
    assert res.focal_prior == {"focal_px": pytest.approx(fe.focal_px), "rel_std": pytest.approx(fe.rel_std),
                               "pairs": fe.pairs_used}
    assert res.estimates[0].focal_px == pytest.approx(fe.focal_px, rel=1e-5)
    # the odometry forms E and R-from-H with it from the first pair on, not from its initial guess
    assert res.deltas[0].focal_px == pytest.approx(fe.focal_px)
    causal = estimate_bag(str(tiny_bag), str(run), cfg, progress=False, focal_lookahead=False)
    assert causal.focal_prior is None and len(causal.estimates) == len(res.estimates)
    assert causal.deltas[0].focal_px != pytest.approx(fe.focal_px)


def test_offline_estimator_with_a_known_focal_gives_it_to_the_odometry(tiny_bag, complete_run):
    """With known intrinsics (``focal_px``) the odometry forms every E, R-from-H and ground plane with that focal
    and does not self-calibrate, as the odometry node with known_intrinsics; there is no whole-bag focal pass."""
    from gm_estimator.estimator.config import EstimatorConfig
    from gm_eval.offline import estimate_bag
    run, _ = complete_run
    cfg = EstimatorConfig.for_variant("complete", window_frames=20, stride_frames=10, iterations=0,
                                      refine_iterations=0, max_refinements=0, focal_px=512.0)
    res = estimate_bag(str(tiny_bag), str(run), cfg, progress=False)
    assert res.focal_prior is None
    assert all(d.focal_px == pytest.approx(512.0) for d in res.deltas)
    assert res.estimates[0].focal_px == pytest.approx(512.0, rel=1e-5)


def test_gm_run_gives_the_estimator_the_whole_bag_focal(tiny_bag, complete_run):
    """gm-run on a recorded bag self-calibrates the focal over all of it before the graph starts; the
    estimator node starts every window from it (its log says so) instead of the running estimates."""
    from gm_eval.offline import whole_bag_focal
    out, summary = complete_run
    fe = whole_bag_focal(str(tiny_bag), progress=False)
    assert summary["focal_prior"]["pairs"] == fe.pairs_used
    assert summary["focal_prior"]["focal_px"] == pytest.approx(fe.focal_px, abs=0.01)
    log = (out.parent / (out.name + ".logs") / "gm_estimator.log").read_text()
    assert f"focal prior {fe.focal_px:.1f} px" in log and "/odometry/focal is not used" in log
    # the odometry node starts from it too: its first delta's E was formed with that focal
    assert f"initial focal {fe.focal_px:.1f} px" in (out.parent / (out.name + ".logs") / "gm_odometry.log").read_text()
    with BagReader(out) as r:
        first = next(m for _, _, m in r.messages(["/odometry/delta"]))
    assert first.focal_px == pytest.approx(fe.focal_px, rel=1e-4)


def test_gm_run_makes_its_focal_pass_only_for_estimators_that_take_a_focal_prior():
    """Variants without odometry ignore its focal, and a focal the user gives needs no estimate."""
    from gm_eval.run import uses_focal_prior
    assert uses_focal_prior("complete", {}) and uses_focal_prior("cvae_ransac", {})
    assert not uses_focal_prior("cvae", {}) and not uses_focal_prior("odometry", {})
    assert not uses_focal_prior("complete", {"focal_px": 500.0})
    assert not uses_focal_prior("complete", {"known_intrinsics": True})


def test_gm_run_goes_on_with_the_running_focal_when_the_bag_breaks_off(tiny_bag, tmp_path, capsys):
    """A truncated bag stops the focal pass with a warning, not the run: the graph plays what it can read."""
    import shutil
    from gm_eval.run import whole_bag_focal_params
    bag = tmp_path / "cut"
    shutil.copytree(tiny_bag, bag)
    (mcap,) = bag.glob("*.mcap")
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])
    params, prior = whole_bag_focal_params(str(bag), {"iterations": 8})
    assert params == {"iterations": 8} and prior is None
    err = capsys.readouterr().err
    assert "warning: the focal pass over the bag stopped" in err and len(err.strip().splitlines()) == 1

"""Evaluator node: scores the estimator's output against ground truth while a bag plays (thesis 5.6.1).

Subscribes the ground truth of a PFST-style bag (/gt/body, /gt/camera_pose, /camera/camera_info)
and the estimate (/estimator/global, gm_msgs/GlobalEstimate; optionally /odometry/delta for a
camera-only score when no GlobalEstimate arrives). Every `report_period_s` and once on shutdown
(SIGINT or SIGTERM) it scores everything received so far with the same core as `gm-score`
(gm_eval.score.RunCollector + score_run) and publishes gm_msgs/EvaluationReport on
/evaluation/report: the four metrics (NaN where they do not apply yet), frames_scored, and
counts and fitted scales in extra_names / extra_values.

    gm-evaluator --ros-args -p report_period_s:=2.0 -p sequence:=my_bag
"""
from __future__ import annotations

import math
import sys

from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

from gm_estimator.ros_runtime import declare, import_message, run_main
from gm_eval import score

REPORT_TOPIC = "/evaluation/report"
REPORT_TYPE = "gm_msgs/msg/EvaluationReport"
REPORT_FRAME = "world"
DEFAULT_REPORT_PERIOD_S = 5.0
DEFAULT_FINAL_ACK_S = 3.0


class Evaluator(Node):
    """Thin adapter: messages into a score.RunCollector, score.score_run into EvaluationReports."""

    def __init__(self):
        super().__init__("gm_evaluator")
        est_topic = declare(self, "estimate_topic", score.ESTIMATE_TOPIC,
                            "gm_msgs/GlobalEstimate topic to score (per frame the final / latest refinement wins).")
        odo_topic = declare(self, "odometry_topic", "",
                            "gm_msgs/CameraDelta topic scored as a camera-only estimate while no GlobalEstimate "
                            f"has arrived (empty: not subscribed; gm-run records {score.ODOMETRY_TOPIC}).")
        body_topic = declare(self, "gt_body_topic", score.GT_BODY_TOPIC, "gm_msgs/GroundTruthBody topic.")
        cam_topic = declare(self, "gt_camera_topic", score.GT_CAMERA_TOPIC,
                            "geometry_msgs/PoseStamped ground-truth T_world_camera (matched to a frame by stamp).")
        info_topic = declare(self, "camera_info_topic", score.CAMERA_INFO_TOPIC,
                             "sensor_msgs/CameraInfo with the true K (ground-truth vertical FoV).")
        report_topic = declare(self, "report_topic", REPORT_TOPIC, "gm_msgs/EvaluationReport output topic.")
        period = declare(self, "report_period_s", DEFAULT_REPORT_PERIOD_S,
                         "Publish a report this often, seconds (and once on shutdown).", low=0.01, high=86400.0)
        self.final_ack_s = declare(self, "final_ack_timeout_s", DEFAULT_FINAL_ACK_S,
                                   "On shutdown, wait up to this long for subscribers to acknowledge the "
                                   "final report, seconds.", low=0.0, high=60.0)
        sequence = declare(self, "sequence", "", "Name of the scored sequence, copied into every report.")
        depth = declare(self, "qos_depth", 1000, "Subscription history depth (reliable QoS).", low=1, high=100000)
        if not est_topic:
            raise ValueError("parameter 'estimate_topic' is empty: name the GlobalEstimate topic")
        self.collector = score.RunCollector(sequence=sequence)
        self.last_result: score.ScoreResult | None = None
        self.reports_published = 0
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE)
        subs = [(body_topic, score.GT_TOPIC_TYPES[score.GT_BODY_TOPIC], self.collector.add_gt_body),
                (cam_topic, score.GT_TOPIC_TYPES[score.GT_CAMERA_TOPIC], self.collector.add_gt_camera_pose),
                (info_topic, score.GT_TOPIC_TYPES[score.CAMERA_INFO_TOPIC], self.collector.add_camera_info),
                (est_topic, score.ESTIMATE_TYPE, self.collector.add_estimate)]
        if odo_topic:
            subs.append((odo_topic, score.ODOMETRY_TYPE, self.collector.add_delta))
        self._subs = [self.create_subscription(import_message(ty), topic, cb, qos) for topic, ty, cb in subs]
        self._report_cls = import_message(REPORT_TYPE)
        self.pub = self.create_publisher(self._report_cls, report_topic,
                                         QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                                                    reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(period, self.publish_report)
        self.get_logger().info(f"scoring {est_topic} against {body_topic}, {cam_topic}, {info_topic}; "
                               f"reports on {report_topic} every {period:g} s")

    def evaluate(self) -> score.ScoreResult:
        """score_run over everything received so far."""
        self.last_result = score.score_run(self.collector.ground_truth(), self.collector.estimate())
        return self.last_result

    def make_report(self, result: score.ScoreResult):
        extras = result.extras()
        return self._report_cls(
            header=self._header(), sequence=result.sequence, variant=result.variant,
            frames_scored=int(result.frames_scored),
            subject_mean_position_error_mm=float(result.subject_mean_position_error_mm),
            camera_path_position_error_mm=float(result.camera_path_position_error_mm),
            fov_error_deg=float(result.fov_error_deg),
            root_relative_mpjpe_mm=float(result.root_relative_mpjpe_mm),
            extra_names=list(extras), extra_values=[float(v) for v in extras.values()])

    def _header(self):
        from std_msgs.msg import Header

        return Header(stamp=self.get_clock().now().to_msg(), frame_id=REPORT_FRAME)

    def publish_report(self) -> None:
        self.pub.publish(self.make_report(self.evaluate()))
        self.reports_published += 1

    def close(self) -> None:
        """The final report (on shutdown), delivered before the node goes away."""
        if not self.context.ok():
            self.get_logger().warning("context already shut down: no final report")
            return
        self.publish_report()
        self.pub.wait_for_all_acked(Duration(seconds=self.final_ack_s))
        r = self.last_result
        self.get_logger().info(
            f"final report: {r.frames_scored} frames scored, subject {_mm(r.subject_mean_position_error_mm)}, "
            f"camera {_mm(r.camera_path_position_error_mm)}, FoV {_deg(r.fov_error_deg)}, "
            f"MPJPE {_mm(r.root_relative_mpjpe_mm)}")


def _mm(x: float) -> str:
    return f"{x:.1f} mm" if math.isfinite(x) else "n/a"


def _deg(x: float) -> str:
    return f"{x:.2f} deg" if math.isfinite(x) else "n/a"


def main(args=None) -> int:
    # run_node installs no rclpy signal handler, so the context still lives in on_shutdown and the
    # final report can be published there.
    return run_main("gm-evaluator", Evaluator, args, errors=(ValueError, LookupError),
                    on_shutdown=lambda n: n.close())


NODE = Evaluator


if __name__ == "__main__":
    sys.exit(main())

"""`make demo`: run the gm graph on the bundled sample bag and show what came out.

Plays bags/sample (a PFST-style bag: procedural motion over a box, follow-fast handheld camera,
90 deg vertical FoV, rendered and degraded images, ground truth) through the detector, the
odometry, the estimator (variant `complete`) and the recorder over real DDS, prints the summary
and scores read back from the output bag, and writes a visual report (gm-report: overlay video,
bird's-eye plot, plots over time, summary.md) to out/demo_report.
"""
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample"
OUT = REPO / "out" / "demo"
REPORT = REPO / "out" / "demo_report"


def main() -> int:
    if not SAMPLE.exists():
        print(f"demo: {SAMPLE} is missing (regenerate it with: gm-synth --terrain single-step "
              "--path follow-fast --vfov 90 --seed 1 --duration 4 --jpeg-quality 80 --out bags/sample)",
              file=sys.stderr)
        return 2
    for p in (OUT, OUT.with_name(OUT.name + ".logs"), REPORT):
        shutil.rmtree(p, ignore_errors=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    bin_dir = Path(sys.executable).parent
    print(f"demo: gm-run --bag {SAMPLE.relative_to(REPO)} --out {OUT.relative_to(REPO)} --variant complete")
    code = subprocess.call([str(bin_dir / "gm-run"), "--bag", str(SAMPLE), "--out", str(OUT),
                            "--variant", "complete", "--json", str(OUT.with_suffix(".json"))])
    if code != 0:
        return code
    subprocess.call([str(bin_dir / "gm-bag"), "info", str(OUT)])
    print(f"demo: gm-report --run {OUT.relative_to(REPO)} --bag {SAMPLE.relative_to(REPO)} --out {REPORT.relative_to(REPO)}")
    code = subprocess.call([str(bin_dir / "gm-report"), "--run", str(OUT), "--bag", str(SAMPLE), "--out", str(REPORT),
                            "--no-progress"])
    print(f"demo: outputs in {OUT.relative_to(REPO)} (open the .mcap in Foxglove: /estimator/markers), node logs "
          f"in {OUT.relative_to(REPO)}.logs/, report in {REPORT.relative_to(REPO)}/")
    return code


if __name__ == "__main__":
    sys.exit(main())

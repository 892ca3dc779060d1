"""`make demo`: run the gm graph on the bundled sample bag and show what came out.

Plays bags/sample (a PFST-style bag: procedural motion over a box, follow-fast handheld camera,
90 deg vertical FoV, rendered and degraded images, ground truth) through the detector, the
odometry and the recorder over real DDS, then prints the summary read back from the output bag.
"""
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SAMPLE = REPO / "bags" / "sample"
OUT = REPO / "out" / "demo"


def main() -> int:
    if not SAMPLE.exists():
        print(f"demo: {SAMPLE} is missing (regenerate it with: gm-synth --terrain single-step "
              "--path follow-fast --vfov 90 --seed 1 --duration 4 --jpeg-quality 80 --out bags/sample)",
              file=sys.stderr)
        return 2
    for p in (OUT, OUT.with_name(OUT.name + ".logs")):
        shutil.rmtree(p, ignore_errors=True)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    bin_dir = Path(sys.executable).parent
    print(f"demo: gm-run --bag {SAMPLE.relative_to(REPO)} --out {OUT.relative_to(REPO)} --variant odometry")
    code = subprocess.call([str(bin_dir / "gm-run"), "--bag", str(SAMPLE), "--out", str(OUT),
                            "--variant", "odometry", "--json", str(OUT.with_suffix(".json"))])
    if code == 0:
        subprocess.call([str(bin_dir / "gm-bag"), "info", str(OUT)])
        print(f"demo: outputs in {OUT.relative_to(REPO)} (open the .mcap in Foxglove), node logs in "
              f"{OUT.relative_to(REPO)}.logs/")
    return code


if __name__ == "__main__":
    sys.exit(main())

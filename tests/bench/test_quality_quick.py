#!/usr/bin/python3
"""`bench/quality.py --quick` end to end (ctest bench_quality_quick): one recipe (zb05) on the
quick sphere and on a static 3-frame sequence, through the real CLI, and checks the values.
Usage: test_quality_quick.py BUILD_DIR. Prints SKIP (exit 0) when numpy/scipy or the
binaries are missing."""
import json
import os
import subprocess
import sys
import tempfile

try:
    import numpy  # noqa: F401
    import scipy  # noqa: F401
except ImportError as e:
    print(f"SKIP: {e} (install python3-numpy python3-scipy: scripts/quickstart.sh)")
    sys.exit(0)

HERE = os.path.dirname(os.path.abspath(__file__))
build = sys.argv[1] if len(sys.argv) > 1 else os.path.join(HERE, "..", "..", "build", "release")
if not os.access(os.path.join(build, "surfstream"), os.X_OK):
    print(f"SKIP: no surfstream in {build}")
    sys.exit(0)

fails = []


def check(what, ok):
    print(("ok   " if ok else "FAIL ") + what)
    if not ok:
        fails.append(what)


with tempfile.TemporaryDirectory() as tmp:
    out = os.path.join(tmp, "q.json")
    p = subprocess.run([sys.executable, os.path.join(HERE, "..", "..", "bench", "quality.py"),
                        "--quick", "--build", build, "--json", out, "--tmp", tmp],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    print(p.stdout)
    check("quality.py --quick exits 0", p.returncode == 0)
    rows = {r["scene"]: r for r in json.load(open(out))["rows"]} if os.path.exists(out) else {}

s = rows.get("quick_sphere", {})
check("one row per quick scene", set(rows) == {"quick_sphere", "static"})
# Band: zb05 at iso 0 on a lattice ball (radius 8 h, jitter ±0.2 h) measured 0.293 r on main
# d1b5d1f; the band allows changes of the method of ±20 % before this test asks for a look.
check(f"zb05 bumps {s.get('bumps_r')} r in [0.23, 0.36]", 0.23 <= s.get("bumps_r", -1) <= 0.36)
check(f"zb05 bias {s.get('bias_r')} r in [-0.35, 0.15]", -0.35 <= s.get("bias_r", -9) <= 0.15)
check(f"env bias {s.get('env_bias_r')} r = bias - {{envelope offset ~1.1 r}}",
      -1.6 <= s.get("env_bias_r", -9) <= -0.8)
check(f"max {s.get('max_r')} r >= bumps, < 2 r",
      s.get("bumps_r", 9) <= s.get("max_r", -1) < 2.0)
check(f"normal RMS {s.get('normal_rms_deg')} deg in [6, 20]", 6 <= s.get("normal_rms_deg", -1) <= 20)
check("one closed component of genus 0",
      s.get("components") == 1 and s.get("closed") is True and s.get("genus") == 0)
check("time and peak RSS reported", s.get("seconds", 0) > 0 and s.get("peak_rss_mb", 0) > 0)
st = rows.get("static", {})
check(f"flicker of a static sequence {st.get('flicker_r')} == 0", st.get("flicker_r") == 0.0)
check("static: 2 frame pairs", len(st.get("flicker_pairs_r", [])) == 2)
if fails:
    print(f"{len(fails)} check(s) failed")
    sys.exit(1)
print("all checks passed")

#!/usr/bin/env bash
# The whole GPU benchmark on a machine with a real GPU (EGL on the NVIDIA driver), offline,
# in a few minutes: ct-head at 512x512 with vicinity shading + halos (fps, VOM share), the
# numba backend beside it, gl-vs-numba agreement, and vom-volume's per-frame term (20 mm,
# on the GPU and in numba). Without ../shared/data/ct-head it
# renders the built-in phantom instead (said in the output). Results: benchmarks/results/.
#
#   bash benchmarks/gpu_check.sh            # targets: >= 60 fps, VOM share < 5%,
#                                           # vom-volume's term <= 2 ms at 512x512
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
[ -x .venv/bin/python ] && PY=.venv/bin/python
mkdir -p benchmarks/results
if ! "$PY" -c "import moderngl" 2>/dev/null; then
    echo "gpu_check: moderngl is missing (pip install -e '.[gl]'; needs no network if the wheel is cached)" >&2
    exit 1
fi
command -v nvidia-smi >/dev/null 2>&1 && nvidia-smi --query-gpu=name,driver_version --format=csv,noheader
"$PY" -c "from vomkit.backends import backend_name; print('auto ->', backend_name('auto')); print('gl   ->', backend_name('gl'))" || exit 1
status=0
for size in 256 512; do
    timeout 300 "$PY" benchmarks/bench_gl.py --scan ct-head --size "$size" --frames 30 --cpu \
        --agreement --vom-volume --json "benchmarks/results/gpu-ct-head-$size.json" || status=1
done
"$PY" - <<'PYEOF' || status=1
import json
r = json.load(open("benchmarks/results/gpu-ct-head-512.json"))["gl"]
ok_fps, ok_share = r["fps_raycast_vom"] >= 60, r["vom_share"] < 0.05
print(f"gpu_check: {r['fps_raycast_vom']:.1f} fps (target 60: {'ok' if ok_fps else 'MISSED'}), "
      f"VOM share {r['vom_share']:.1%} (target < 5%: {'ok' if ok_share else 'MISSED'})")
v = json.load(open("benchmarks/results/gpu-ct-head-512.json"))["vom_volume"]
print(f"gpu_check: vom-volume term {v['term_ms']:.3f} ms at 512x512 (target 2 ms: "
      f"{'ok' if v['term_ms'] <= 2.0 else 'MISSED'}), with the effects {v['shade_ms']:.3f} ms, "
      f"numba {v['cpu_term_ms']:.1f} ms")
PYEOF
exit $status

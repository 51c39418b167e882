#!/usr/bin/env bash
# The whole GPU benchmark on a machine with a real GPU (EGL on the NVIDIA driver), offline,
# in a few minutes: ct-head at 512x512 with vicinity shading + halos (fps, VOM share), the
# numba backend beside it, gl-vs-numba agreement, and vom-volume's per-frame term (20 mm,
# on the GPU and in numba). Without ../shared/data/ct-head it renders the built-in phantom
# instead (said in the output). Then the viewer's still frame on the gl backend
# (bench_viewer.py, server mode, no browser): release to full-quality frame ready against
# 150 ms, drag fps against 20. Results: benchmarks/results/.
#
#   bash benchmarks/gpu_check.sh            # targets: >= 60 fps, VOM share < 5%,
#                                           # vom-volume's term <= 2 ms at 512x512
#   VOMKIT_GPU_CHECK_VIEWER_SIZE=128 bash benchmarks/gpu_check.sh   # the viewer's frame edge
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

# -- the viewer's still frame on the gl backend (bench_viewer.py, server mode) -------------
# What `vomkit view --backend gl` does for every change, without a browser: a few short drags
# at the level of detail, each let go, and the full-quality frame ready to push (cast, effects,
# PNG). ct-head as the target states it (--preset ct-bone --shift 1024); the phantom, in HU,
# with the preset unshifted.
viewer_size=${VOMKIT_GPU_CHECK_VIEWER_SIZE:-512}
viewer_json="benchmarks/results/gpu-viewer-still-frame-$viewer_size.json"
ct_head="${VOMKIT_DATA:-../shared/data}/ct-head/CThead.nhdr"
if [ -f "$ct_head" ]; then
    viewer_scene=(--scan "$ct_head" --preset ct-bone --shift 1024)
else
    echo "gpu_check: no $ct_head, the viewer check renders the built-in phantom"
    viewer_scene=(--preset ct-bone)
fi
rm -f "$viewer_json"
timeout 240 "$PY" benchmarks/bench_viewer.py --backend gl "${viewer_scene[@]}" \
    --size "$viewer_size" --repeats 5 --drag-seconds 1.5 --releases 5 --json "$viewer_json" \
    || status=1
"$PY" - "$viewer_json" <<'PYEOF' || status=1
import json
import sys

r = json.load(open(sys.argv[1]))
ms = r["release to full frame, median of the releases_ms"]
fps = r["drag fps (level of detail), median of the released drags"]
n = sum(k.startswith("drag (level of detail), then released") for k in r)
print(f"gpu_check: viewer still frame ({r['backend']}, {r['volume']}, {r['size']}x{r['size']}): "
      f"release to frame ready {ms:.1f} ms, median of {n} (target 150 ms: "
      f"{'ok' if ms <= 150 else 'MISSED'}), drag {fps:.1f} fps "
      f"(target 20: {'ok' if fps >= 20 else 'MISSED'})")
PYEOF
exit $status

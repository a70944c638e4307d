#!/usr/bin/env bash
# The GPU measurement of issue 13 in one go (under 10 minutes on an H100-class card): 3D dam
# breaks of ≈ 100k and ≈ 1M fluid particles, float32, on the device-resident neighbour
# backend (jax-cells): ms/step, particle-steps/s and peak device memory, as JSON.
#
#   bash experiments/gpu_benchmark.sh          # writes $OUT/gpu_benchmark.json if OUT is
#                                              # set, else experiments/out/gpu_benchmark.json
#
# Environment: PYTHON (default python3), STEPS (timed steps per chunk, default 20), REPEATS
# (default 3), WARMUP (steps before timing, default 40).
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-python3}
OUT_DIR=${OUT:-experiments/out}
STEPS=${STEPS:-20}
REPEATS=${REPEATS:-3}
WARMUP=${WARMUP:-40}
mkdir -p "$OUT_DIR"
export PYTHONUNBUFFERED=1

sees_gpu() {
    "$PY" - <<'EOF' 2>/dev/null
import sys
import jax
try:
    sys.exit(0 if jax.devices("gpu") else 1)
except RuntimeError:
    sys.exit(1)
EOF
}

# 1. jaxsph, and a jaxlib GPU plugin matching the installed jax.
if ! "$PY" -m pip install -q -e . ; then
    # No package index (an offline GPU node): run from the source tree with what is there.
    echo "pip install -e . failed: running jaxsph from the source tree ($PWD)"
    export PYTHONPATH="$PWD${PYTHONPATH:+:$PYTHONPATH}"
fi
if ! sees_gpu; then
    JAX_VERSION=$("$PY" -m pip show jax 2>/dev/null | awk '/^Version:/ {print $2}')
    echo "JAX sees no GPU: installing jax[cuda12]==${JAX_VERSION}"
    "$PY" -m pip install -q "jax[cuda12]==${JAX_VERSION}" || true
fi
if ! sees_gpu; then
    echo "error: JAX finds no GPU (jax $("$PY" -c 'import jax; print(jax.__version__)' 2>&1));" \
         "install a jaxlib CUDA plugin matching it" >&2
    exit 2
fi
"$PY" -c "import jax, jaxsph; print('jax', jax.__version__, jax.devices(), 'jaxsph', jaxsph.__file__)" || exit 2
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader 2>/dev/null || true

# 2. One process per case (a failure or a time-out of the large one keeps the small one's
#    numbers); budgets, compiles and the host-side build included: 100k 2.5 min, 1M 6.5 min
#    (its build took 2 min and 3.8 GB on a 2-core CPU).
status=0
for spec in "3d-100k 150" "3d-1m 400"; do
    set -- $spec
    timeout "$2" "$PY" experiments/benchmark.py --platform gpu --backend jax-cells \
        --cases "$1" --steps "$STEPS" --repeats "$REPEATS" --warmup "$WARMUP" \
        --out "$OUT_DIR/gpu_benchmark_$1.json" 2>&1 | tee "$OUT_DIR/gpu_benchmark_$1.log"
    rc=${PIPESTATUS[0]}
    [ "$rc" -eq 0 ] || { echo "case $1 failed (exit $rc)"; status=1; }
done

# 3. One JSON with every case that finished.
"$PY" - "$OUT_DIR" <<'EOF'
import json, pathlib, sys
out = pathlib.Path(sys.argv[1])
rows = []
for name in ("3d-100k", "3d-1m"):
    f = out / f"gpu_benchmark_{name}.json"
    if f.exists():
        rows += json.loads(f.read_text())
(out / "gpu_benchmark.json").write_text(json.dumps(rows, indent=2))
for r in rows:
    mem = "n/a" if r.get("device_peak_gb") is None else f"{r['device_peak_gb']:.2f} GB"
    print(f"{r['case']}: {r['fluid']} fluid, {r['ms_per_step']:.2f} ms/step, "
          f"{r['particle_steps_per_s']:.3g} particle-steps/s, rebuild {r['rebuild_ms']:.2f} ms, "
          f"device peak {mem} ({r['device']})")
print(f"wrote {out / 'gpu_benchmark.json'}")
EOF
exit $status

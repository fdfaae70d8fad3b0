#!/usr/bin/env bash
# The device check (issue 18): on a machine with a GPU, set up what it lacks beyond
# scripts/setup.sh (the OpenCL ICD loader; NVIDIA's driver brings its own ICD, which is registered
# if only its file is missing), then, on the GPU's OpenCL device:
#   1. the per-device kernel tests (pytest -m per_device: every device present, PoCL at LANES 1
#      and 8, the GPU at the LANES its probe picks);
#   2. LANES 1 against LANES 8: a short run of the shipped methods at both, PSNR within 0.05 dB;
#   3. `workbench bench --profile` of brick pan at 1024×768 on the GPU, and the same command on
#      PoCL beside it (the same session, fewer frames).
# Everything is written under OUT (logs, devices.txt, the profiles, summary.txt); each step has a
# time limit, all together under 8 minutes. Without a GPU it runs the PoCL fallback: the same
# steps on PoCL at a small size (about two minutes on two cores).
#   scripts/device-check.sh OUT
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:?usage: scripts/device-check.sh OUT}
mkdir -p "$out"
out=$(cd "$out" && pwd)
: >"$out/summary.txt"
t0=$SECONDS
say() { echo "device-check: $*" | tee -a "$out/summary.txt"; }
step() {  # step NAME LIMIT_S CMD...: run with a time limit, log to OUT/NAME.log, note the result
  local name=$1 limit=$2; shift 2
  local s=$SECONDS rc=0
  timeout "$limit" "$@" >"$out/$name.log" 2>&1 || rc=$?
  say "$name: rc $rc in $((SECONDS - s)) s (log: $name.log)"
  return 0
}

# {{{ setup: the venv, the ICD loader, NVIDIA's ICD file
[ -x .venv/bin/workbench ] || bash scripts/setup.sh
SUDO=""
if [ "$(id -u)" -ne 0 ] && command -v sudo >/dev/null; then SUDO="sudo"; fi
if ! ldconfig -p 2>/dev/null | grep -q 'libOpenCL\.so\.1'; then
  # pyopencl's wheel brings an ICD loader of its own; the system one serves clinfo and source builds.
  if command -v apt-get >/dev/null; then
    { $SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq ocl-icd-libopencl1 clinfo; } \
      >"$out/apt.log" 2>&1 && say "installed ocl-icd-libopencl1" || say "apt could not install ocl-icd-libopencl1 (offline?)"
  fi
fi
if ldconfig -p 2>/dev/null | grep -q 'libnvidia-opencl\.so\.1' && ! grep -qs nvidia /etc/OpenCL/vendors/*.icd; then
  # A container with the driver's libraries mounted but not its ICD file (nvidia-container-toolkit).
  $SUDO mkdir -p /etc/OpenCL/vendors && echo libnvidia-opencl.so.1 | $SUDO tee /etc/OpenCL/vendors/nvidia.icd >/dev/null
  say "registered /etc/OpenCL/vendors/nvidia.icd"
fi
command -v nvidia-smi >/dev/null && nvidia-smi -L >"$out/nvidia-smi.txt" 2>&1 || true
# }}}

# {{{ devices: the GPU's OpenCL device, else PoCL
.venv/bin/workbench devices >"$out/devices.txt" 2>&1 || true
gpu=$(.venv/bin/python - <<'EOF'
from workbench.engine.devices import GpuError, devices
try:
    gpus = [d for d in devices() if "GPU" in d.type.split("/")]
except GpuError:
    gpus = []
print(gpus[0].spec if gpus else "")
EOF
)
pocl=$(.venv/bin/python -c 'from workbench.engine.devices import default_device, devices; print(default_device(devices()).spec)')
if [ -n "$gpu" ]; then
  say "GPU device: $gpu"
  device=$gpu size=1024x768 frames=20 pocl_frames=6 lanes_size=256x192
else
  say "no GPU device: the PoCL fallback on '$pocl'"
  device=$pocl size=256x192 frames=6 pocl_frames=0 lanes_size=48x36
fi
# }}}

# 1. the kernel tests on every device (and PoCL at both LANES)
step tests 240 .venv/bin/python -m pytest -q -m per_device -p no:cacheprovider \
  tests/test_rays.py tests/test_materials.py tests/test_lanes.py tests/test_amortized_reference.py \
  tests/test_reproject.py tests/test_jittered.py tests/test_taa.py
tail -n 3 "$out/tests.log" | tee -a "$out/summary.txt"

# 2. LANES 1 against LANES 8 on the device: the same images (PSNR within 0.05 dB per method)
for lanes in 1 8; do
  step "lanes$lanes" 90 env WORKBENCH_LANES=$lanes .venv/bin/workbench run sessions/brick_pan.toml --device "$device" \
    --size "$lanes_size" --frames 4 --gt-samples 16 --methods noaa,jittered,ss4,amortized,taa --quiet \
    --out "$out/lanes$lanes"
done
.venv/bin/python - "$out" <<'EOF' | tee -a "$out/summary.txt"
import json, sys
from pathlib import Path
out = Path(sys.argv[1])
try:
    a, b = (json.loads((out / f"lanes{n}" / "summary.json").read_text()) for n in (1, 8))
except OSError as exc:
    sys.exit(print(f"device-check: lanes: no summary ({exc})"))
worst = max(abs(a["methods"][m]["psnr_mean"] - b["methods"][m]["psnr_mean"]) for m in a["methods"])
ok = worst <= 0.05 and (a["lanes"], b["lanes"]) == (1, 8)
print(f"device-check: lanes 1 vs 8: largest PSNR difference {worst:.4f} dB ({'OK' if ok else 'FAIL'})")
EOF

# 3. the profile at full size on the device, and PoCL beside it (same command, same session; one
#    run each, --repeats 1, to stay within the 8 minutes)
step profile 150 .venv/bin/workbench bench sessions/brick_pan.toml --profile --repeats 1 --size "$size" --frames "$frames" \
  --device "$device" --quiet --out "$out/profile"
if [ "$pocl_frames" -gt 0 ]; then
  step profile_pocl 120 .venv/bin/workbench bench sessions/brick_pan.toml --profile --repeats 1 --size "$size" \
    --frames "$pocl_frames" --device "$pocl" --quiet --out "$out/profile_pocl"
fi
for f in "$out"/profile*/profile.md; do
  [ -f "$f" ] || continue
  { echo "== ${f#"$out"/}"; grep -E "^Device:|^amortized:|^\| (noaa|ss4|amortized) " "$f" || true; } | tee -a "$out/summary.txt"
done
say "done in $((SECONDS - t0)) s"

#!/usr/bin/env bash
# Makes `import torch` work on the libtorch wheel ./huge installed (pip --no-deps), for the learn
# bench's Python baseline (benches/python/learn_baseline.py). Once, into
# ${HUGE_CACHE:-~/.cache/huge}/torch-py; about 2.4 GB, nearly all of it CUDA libraries: the
# wheel's libtorch_python links them even where no GPU is used. Versions are those torch
# 2.13.0's own metadata pins (its cuda-toolkit 13.0.3 extras).
set -euo pipefail
cache=${HUGE_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/huge}
dir="$cache/torch-py"
[[ -f "$dir/.complete" ]] && exit 0
echo "[huge] installing what 'import torch' needs for the Python baseline into $dir (once, about 2.4 GB)" >&2
rm -rf "$dir.partial"
python3 -m pip install --quiet --disable-pip-version-check --no-deps --target "$dir.partial" \
  typing_extensions sympy mpmath networkx jinja2 markupsafe fsspec filelock \
  "nvidia-cudnn-cu13==9.20.0.48" "nvidia-cusparselt-cu13==0.8.1" "nvidia-nccl-cu13==2.29.7" \
  "nvidia-nvshmem-cu13==3.4.5" "nvidia-cublas==13.1.1.3.*" "nvidia-cuda-nvrtc==13.0.88.*" \
  "nvidia-cufft==12.0.0.61.*" "nvidia-cufile==1.15.1.6.*" "nvidia-curand==10.4.0.35.*" \
  "nvidia-cusparse==12.6.3.3.*" "nvidia-nvjitlink==13.0.88.*"
touch "$dir.partial/.complete"
mv "$dir.partial" "$dir"

#!/usr/bin/env bash
# Side-by-side training benchmark: our GPL network (`bench bench-train`) against the same
# network in PyTorch CPU (gpl_reference.py), same shapes, batch and thread count.
# Opt-in, not part of CI: the first run creates a venv with torch from PyPI (≈ 5 GB, the
# CUDA build; it runs on CPU). Usage: benches/reference/run.sh [--threads 2] [--batch 30]
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
venv="${LB_TORCH_VENV:-$HOME/.cache/lifelong-bench/torch-venv}"
if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import torch, numpy" 2>/dev/null; then
    echo "creating $venv with torch and numpy (large download) ..." >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q torch numpy
fi
(cd "$root" && cargo build --release --quiet --bin bench)
ours_bin="${CARGO_TARGET_DIR:-$root/target}/release/bench"
ratio() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.2f", a / b }'; }
field() { grep "^$1" | awk '{print $3}'; }
for variant in "" "--no-spherical"; do
    ours="$("$ours_bin" bench-train "$@" $variant)"
    ref="$("$venv/bin/python" "$here/gpl_reference.py" "$@" $variant)"
    echo "== ours (lifelong-bench nn)"; echo "$ours"
    echo "== reference (PyTorch CPU)"; echo "$ref"
    s1="$(echo "$ours" | field train_step_ms)"; s2="$(echo "$ref" | field train_step_ms)"
    i1="$(echo "$ours" | field infer_200_ms)"; i2="$(echo "$ref" | field infer_200_ms)"
    echo "== ratio ours/PyTorch: train step $(ratio "$s1" "$s2")×, 200-frame inference $(ratio "$i1" "$i2")×"
    echo
done

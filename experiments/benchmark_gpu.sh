#!/usr/bin/env bash
# The GPU rows of docs/results/performance.md: our update, the peer's beside it in the same
# process, and reward-free adaptation against real time, on one CUDA device.
#
#   bash experiments/benchmark_gpu.sh PEER_SRC [OUT_DIR]
#
# PEER_SRC is a NM512/r2dreamer source tree (commit 546e4fa), kept outside the repository; the peer
# needs omegaconf, tensordict and pyvers (pip install omegaconf==2.4.0 tensordict==0.15.7
# pyvers==0.2.3, or from wheels brought along: pip install --no-index --find-links WHEELS ...).
# Each command appends its result to OUT_DIR/*.log; the peer comparisons also to OUT_DIR/peer.jsonl.
# Compiling takes a few minutes per command on the first run.
set -euo pipefail
peer=${1:?usage: benchmark_gpu.sh PEER_SRC [OUT_DIR]}
out=${2:-runs/benchmark_gpu}
mkdir -p "$out"
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee "$out/gpu.txt"

# Ours alone: CUDA graph + bf16 + compiled loops (the CUDA defaults), then without the graph.
python -m experiments.benchmark --size size1m --device cuda --obs-dim 39 --action-dim 12 --updates 200 \
    | tee -a "$out/update.log"
python -m experiments.benchmark --size size1m --device cuda --obs-dim 39 --action-dim 12 --updates 50 --no-cuda-graph \
    | tee -a "$out/update.log"

# Ours beside the peer, interleaved: size1m 16 x 64, then the cpu protocol's model (8 x 32, ours
# imagining from the last 8 states; the peer has no such setting and imagines from all 32).
python -m experiments.benchmark_peer --peer "$peer" --device cuda --compile --rounds 5 --json "$out/peer.jsonl" \
    | tee -a "$out/peer.log"
python -m experiments.benchmark_peer --peer "$peer" --device cuda --compile --rounds 5 --batch-size 8 --batch-length 32 \
    --imag-last 8 --json "$out/peer.jsonl" | tee -a "$out/peer.log"
python -m experiments.benchmark_peer --peer "$peer" --device cuda --compile --rounds 5 --batch-size 8 --batch-length 32 \
    --json "$out/peer.jsonl" | tee -a "$out/peer.log"

# Reward-free adaptation on one world per task: paper ratio 2048 and the cpu protocol's 256.
python -m experiments.benchmark_adaptation --device cuda --updates 500 | tee -a "$out/adaptation.log"

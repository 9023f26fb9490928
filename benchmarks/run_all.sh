#!/usr/bin/env bash
# Rerun every speed benchmark and record it in docs/performance.md (docs/rope.md for the rope env's timings).
# Run it on a quiet machine, from anywhere:   ./dev bash benchmarks/run_all.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python -m benchmarks.bench_symbolic --repeats 20 --write
python -m benchmarks.bench_renderer --frames 100000 --batch 256 --threads 1 2 --write
python -m benchmarks.bench_ensemble --presets quick paper --threads 1 2 --train-steps 10 --paper-train-steps 2 --latency-reps 100 --write
python -m benchmarks.bench_gp_variance --fit-iterations 60 --repeats 3 --threads 2 --write
python -m benchmarks.bench_mppi --commands 30 --tasks 2 --threads 2 --write
python -m benchmarks.bench_control_step --steps 10 --threads 1 2 --write
python -m benchmarks.bench_sysid --write
python -m benchmarks.bench_frames --write
python -m benchmarks.rope_timings --write
python -m benchmarks.bench_rope_renderers --frames 1024 --repeats 3 --write
if [ -f benchmarks/bench_baselines.py ]; then python -m benchmarks.bench_baselines --write; fi

#!/usr/bin/env bash
# The GPU rows of docs/benchmarks.md that a CPU cannot give, most wanted first, each JSON written as it goes.
#   bash scripts/bench_gpu.sh OUT_DIR [DEVICE]      (DEVICE: cuda:0 by default)
# Every benchmark runs under a time limit (seconds, $IFG_WARP_BENCH_LIMIT, default 540), so a time-boxed GPU
# still returns what finished. Name the card in the file names when you copy them to docs/bench/
# (e.g. throughput_b1024_h100.json) and list them in ifg_warp/bench/report.py's FILES.
set -u
out=${1:?give the output folder}
dev=${2:-cuda:0}
limit=${IFG_WARP_BENCH_LIMIT:-540}
mkdir -p "$out"
run() {  # name, then the bench command's arguments
    local name=$1; shift
    echo "== $name: ifg-warp bench $*"
    timeout "$limit" ifg-warp bench "$@" || echo "!! $name stopped (exit $?)"
}
torch_dev=$dev; [[ $dev == cuda:* ]] && torch_dev=cuda:${dev#cuda:}
run sampler     sampler --device "$torch_dev" --n 64 1024 --train-batch 256 --out "$out/sampler.json"
run bps         bps --device "$dev" --batch 1 64 1024 --out "$out/bps.json"
run throughput  throughput --device "$dev" --batch 1024 --out "$out/throughput_b1024.json"
run real        real --device "$dev" --batch 1024 --simulate 64 --objects tomato_soup_can stanford_bunny \
                --out "$out/real_quality_b1024_rest.json"
python -m pytest -q -m cuda tests 2>&1 | tail -3

#!/usr/bin/env bash
# The GPU rows of docs/benchmarks.md, most wanted first, each JSON written as it goes.
#   bash scripts/bench_gpu.sh OUT_DIR [DEVICE [NAME ...]]   (DEVICE: cuda:0 by default; NAMEs: a subset, in order)
# NAMEs: throughput clutter sampler sampler-eval bps real real-teapot squeeze-load cuda-tests. Every benchmark runs under a time limit (seconds,
# $IFG_WARP_BENCH_LIMIT, default 540), so a time-boxed GPU still returns what finished; a fresh machine spends
# minutes compiling kernels and decomposing meshes in the first benchmark's warm-up. clutter resumes: run it again with
# the same OUT_DIR (kept on the machine) to add the scenes the time limit left out; sampler-eval (two datasets, two
# full-size models: about 30 min on an H100) keeps its datasets and checkpoints in OUT_DIR/sampler_eval_work, so the
# same command again continues where the limit stopped it. Name the card in the file
# names when you copy them to docs/bench/ (e.g. throughput_b1024_h100.json) and list them in
# ifg_warp/bench/report.py's FILES.
set -u
out=${1:?give the output folder}
dev=${2:-cuda:0}
shift $(( $# < 2 ? $# : 2 ))
names=("$@")
[ ${#names[@]} -eq 0 ] && names=(throughput clutter sampler sampler-eval bps real real-teapot squeeze-load cuda-tests)
limit=${IFG_WARP_BENCH_LIMIT:-540}
mkdir -p "$out"
run() {  # name, then the bench command's arguments
    local name=$1; shift
    echo "== $name: ifg-warp bench $* ($(date +%T))"
    timeout "$limit" ifg-warp bench "$@" || echo "!! $name stopped (exit $?)"
}
for name in "${names[@]}"; do
    case $name in
        throughput) run throughput throughput --device "$dev" --batch 1024 --out "$out/throughput_b1024.json" ;;
        clutter)    run clutter clutter --device "$dev" --scenes 35 --grasps 256 --simulate 256 --resume \
                        --out "$out/clutter.json" ;;
        sampler)    run sampler sampler --device "$dev" --n 64 1024 --train-batch 256 --out "$out/sampler.json"
                    run sampler-graph sampler --device "$dev" --n 64 1024 --train-batch 0 --cuda-graph \
                        --out "$out/sampler_cuda_graph.json"
                    python -m pytest -q tests/test_sampler_condition.py 2>&1 | tail -2 ;;
        sampler-eval) run sampler-eval sampler-eval --device "$dev" --refine-steps 20 --work "$out/sampler_eval_work" \
                        --out "$out/sampler_eval.json" ;;
        bps)        run bps bps --device "$dev" --batch 1 64 1024 --out "$out/bps.json" ;;
        real)       run real real --device "$dev" --batch 1024 --simulate 64 --objects mustard_bottle power_drill \
                        --out "$out/real_quality_b1024_real_mass.json" ;;
        real-teapot)  # the teapot's rows of the real set (its cavity made solid), to replace those of the B = 1024 table
                    run real-teapot real --device "$dev" --batch 1024 --simulate 64 --objects teapot \
                        --out "$out/real_quality_b1024_teapot.json" ;;
        squeeze-load)  # protocol.squeeze_load_mass=0.4 against the default, same run: the objects above 0.4 kg
                    run squeeze-real real --device "$dev" --batch 1024 --simulate 64 --objects power_drill \
                        mustard_bottle master_chef_can cracker_box --sim-set protocol.squeeze_load_mass=0.4 \
                        --out "$out/real_squeeze_load_b1024.json"
                    for s in 0.4 none; do
                        run "squeeze-builtin-$s" sim-success --device "$dev" --grasps 128 --objects drill \
                            $([ $s = none ] || echo --sim-set protocol.squeeze_load_mass=$s) \
                            --out "$out/sim_success_drill_squeeze_load_$s.json"
                    done ;;
        cuda-tests) python -m pytest -q -m cuda tests 2>&1 | tail -3 ;;
        *) echo "!! unknown benchmark name: $name (throughput clutter sampler sampler-eval bps real real-teapot squeeze-load cuda-tests)"; exit 2 ;;
    esac
done

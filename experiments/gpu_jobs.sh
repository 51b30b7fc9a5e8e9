# GPU jobs for the lent machine, as shell functions; source after experiments/device_setup.sh:
#
#   source experiments/device_setup.sh; source experiments/gpu_jobs.sh; job_env_bench; job_pretrain 4.5
#
# Every job writes its log and results straight to $OUT (what a call cut off by its limit, or a
# machine taken back, has written is still returned); warp's per-module load lines are dropped from
# the logs. State that a later call on the same warm machine resumes from lives under /root.
# A call returns at most 8 files: each job's comment says which it writes; set LOGS=/root/logs to
# keep the logs there instead (their tails are printed, and the output's tail comes back).

# Where the training state a later call resumes from lives (and job_resume_check's segments).
PT_DIR=${PT_DIR:-/root/pt} RC_DIR=${RC_DIR:-/root/rc}

_log() { grep --line-buffered -v -E "^Module |^Warp |^   (CUDA|Devices|Kernel cache|\"cuda|\"cpu)|^     /root/.cache"; }

# bench_env.json, bench_env.log: env vs raw mjx.step, warp, body-floor contacts. Give it 200 s on a
# fresh machine: on 2026-12-15 (H100, cold cache) 80 s did not reach the first row (two compiles).
job_env_bench() {
  mkdir -p "${LOGS:-$OUT}"
  local batches=${1:-8192} modes=${2:-floor} impl=${3:-warp}
  timeout "${BENCH_ENV_TIMEOUT:-200}" python experiments/bench_env.py --impl "$impl" --modes "$modes" \
    --batches "$batches" --steps 50 --out "$OUT/bench_env.json" 2>&1 | _log > "${LOGS:-$OUT}/bench_env.log"
  tail -8 "${LOGS:-$OUT}/bench_env.log"
}

# bench_env_warp.json/.log, bench_env_jax.json/.log: the env issue's grid in one call. warp first
# (floor, full, feet at 4096/8192/16384: 3/4 of `limit`), then jax with the time left (floor, feet,
# full at 4096/8192; jax's full self-collision is slow, so it comes last and may be cut). Each
# script rewrites its JSON after every configuration, so a cut-off run keeps what it measured.
job_env_grid() {
  mkdir -p "${LOGS:-$OUT}"
  local limit=${1:-560} start=$SECONDS
  timeout $((limit * 3 / 4)) python experiments/bench_env.py --impl warp --modes floor,full,feet \
    --batches 4096,8192,16384 --steps 100 --out "$OUT/bench_env_warp.json" 2>&1 \
    | _log > "${LOGS:-$OUT}/bench_env_warp.log"
  tail -10 "${LOGS:-$OUT}/bench_env_warp.log"
  timeout $((limit - (SECONDS - start))) python experiments/bench_env.py --impl jax \
    --modes floor,feet,full --batches 4096,8192 --steps 100 --out "$OUT/bench_env_jax.json" 2>&1 \
    | _log > "${LOGS:-$OUT}/bench_env_jax.log"
  tail -8 "${LOGS:-$OUT}/bench_env_jax.log"
}

# /root/pt (the training state a call leaves for the next: state.json + state-[ab].NN, eval.json),
# seeded on a fresh machine from a carried .pt/ (git-excluded: those files from an earlier call's
# $OUT; 47 MiB at 8192 envs, with the lean tree ~56 MiB, so carry it in a call of its own), else
# from an older .pt/ of policy.msgpack(+.json), disc.msgpack and eval.json, else from the committed
# controller (mjxrestore/data/policies/default.msgpack(+.json, _eval.json: the clip start weights
# of the resumed run come from that evaluation) and its discriminator,
# experiments/results/pretrain_state/disc.msgpack); the last two resume without the optimisers'
# state (pretrain_gpu.py says so). Nothing when none is there.
_seed_pt() {
  local shipped=mjxrestore/data/policies/default.msgpack disc=experiments/results/pretrain_state/disc.msgpack
  { [ -f $PT_DIR/state.json ] || [ -f $PT_DIR/policy.msgpack ]; } && return
  mkdir -p $PT_DIR
  if [ -f .pt/state.json ]; then
    cp .pt/state.json .pt/state-[ab].* $PT_DIR/
    if [ -f .pt/eval.json ]; then cp .pt/eval.json $PT_DIR/; fi
  elif [ -f .pt/policy.msgpack ] && [ -f .pt/disc.msgpack ]; then
    cp .pt/policy.msgpack .pt/policy.msgpack.json .pt/disc.msgpack $PT_DIR/
    if [ -f .pt/eval.json ]; then cp .pt/eval.json $PT_DIR/; fi
  elif [ -f "$shipped" ] && [ -f "$disc" ]; then
    cp "$shipped" $PT_DIR/policy.msgpack && cp "$shipped.json" $PT_DIR/policy.msgpack.json \
      && cp "$disc" $PT_DIR/ && cp "${shipped%.msgpack}_eval.json" $PT_DIR/eval.json
  fi
}

# The training state a run wrote to folder $1 becomes /root/pt (swapped in whole, so a copy cut
# off leaves the previous one); its metrics ($2, default $1/metrics.jsonl) are appended to
# /root/pt/metrics_all.jsonl.
_keep_pt() {
  local src=$1 metrics=${2:-$1/metrics.jsonl}
  [ -f "$src/state.json" ] || return 0
  rm -rf $PT_DIR.new && mkdir -p $PT_DIR.new
  cp "$src"/state.json "$src"/state-[ab].* $PT_DIR.new/ || return 1
  if [ -f "$src/eval.json" ]; then cp "$src/eval.json" $PT_DIR.new/; fi
  if [ -f $PT_DIR/metrics_all.jsonl ]; then cp $PT_DIR/metrics_all.jsonl $PT_DIR.new/; fi
  if [ -f "$metrics" ]; then cat "$metrics" >> $PT_DIR.new/metrics_all.jsonl; fi
  rm -rf $PT_DIR && mv $PT_DIR.new $PT_DIR
}

_pt_resume() {  # the --resume arguments for /root/pt (none when it holds nothing to resume from)
  if [ -f $PT_DIR/state.json ] || { [ -f $PT_DIR/policy.msgpack ] && [ -f $PT_DIR/disc.msgpack ]; }; then
    echo --resume $PT_DIR
  fi
}

# state.json + state-a.NN (the whole training state: 3 parts, 47 MiB at 8192 envs), metrics.jsonl,
# evals.jsonl, eval.json, pretrain.log: 8 files (policy.msgpack and disc.msgpack are derived from
# the state: `pretrain_gpu.py --export-only --resume DIR --out DIR2`, as install_gpu_results.sh
# does). Resumes from /root/pt (seeded by _seed_pt on a fresh machine) and leaves its state there
# for the next call. PRETRAIN_FRESH=1: start anew. Carry the returned state files as .pt/ for a
# later session.
job_pretrain() {
  local minutes=${1:-4.5} limit=${2:-440}; if [ $# -ge 2 ]; then shift 2; else shift $#; fi
  if [ "${PRETRAIN_FRESH:-0}" = 1 ]; then rm -rf $PT_DIR; else _seed_pt; fi
  # --deadline: training stops in time for the final export and eval (imports take ~15 s more).
  timeout "$limit" python experiments/pretrain_gpu.py --minutes "$minutes" $(_pt_resume) --out "$OUT" \
    --exports none --deadline $((limit - 20)) \
    env.num_envs=8192 humanoid.contact_mode=floor env.impl=warp "$@" 2>&1 | _log > "$OUT/pretrain.log"
  grep -E "training state|compiled|resumed|saved|eval|clip start" "$OUT/pretrain.log"; grep "^it " "$OUT/pretrain.log" | tail -3
  _keep_pt "$OUT"
  local n; n=$(ls -A "$OUT" | wc -l); [ "$n" -le 8 ] || echo "job_pretrain: $n files in \$OUT, a call returns 8"
}

# metrics.jsonl (every segment's rows, in order), resume_check.log (every segment's log),
# state.json + state-a.NN and eval.json of the last segment (8 files at 8192 envs with the snapshot): SEGMENTS runs of
# pretrain_gpu.py back to back, each a fresh process resuming from the training state the previous
# one wrote, so that one call shows the training curve across SEGMENTS - 1 resumes (issue 35: no
# drop in episode length beyond run-to-run noise). `MINUTES_PER_SEGMENT SEGMENTS [overrides]`. The
# first segment resumes from /root/pt (_seed_pt: the committed controller resumes without the
# optimisers' state, so its first boundary shows the old restart; PRETRAIN_FRESH=1: from scratch),
# and the last state becomes /root/pt. No evaluation but the last segment's: while segments are
# shorter than --reweight-minutes (3) the clip start weights stay those the first one resumed with,
# carried in the state. Each segment's limit is its minutes + RC_OVERHEAD s (build, compile, saves;
# 150 suits a cold compile cache, the later segments load the first one's program from it), the
# last one's RC_EVAL (60) s more, all cut to end by RC_LIMIT (570) s. Extra pretrain_gpu.py flags:
# RC_ARGS. The curve around each resume is printed at the end (pretrain_gpu.py --curve). The
# segments save the envs' snapshot (--state-mib RC_STATE_MIB, 64: four parts at 8192 envs, so 8
# files come back), so their envs continue their episodes across the resumes; RC_STATE_MIB=48
# restarts them as job_pretrain's resumes do.
job_resume_check() {
  local minutes=${1:-1.5} segments=${2:-3}; if [ $# -ge 2 ]; then shift 2; else shift $#; fi
  if [ "${PRETRAIN_FRESH:-0}" = 1 ]; then rm -rf $PT_DIR; else _seed_pt; fi
  local root=$RC_DIR k dir limit left eval_flag log="$OUT/resume_check.log" start=$SECONDS
  rm -rf "$root"; mkdir -p "$root"; : > "$OUT/metrics.jsonl"; : > "$log"
  local resume; resume=$(_pt_resume)
  for k in $(seq 1 "$segments"); do
    dir="$root/seg$k"; mkdir -p "$dir"
    limit=$(awk -v m="$minutes" -v o="${RC_OVERHEAD:-150}" 'BEGIN {print int(m * 60 + o)}')
    eval_flag=--no-eval
    if [ "$k" = "$segments" ]; then eval_flag=; limit=$((limit + ${RC_EVAL:-60})); fi
    left=$(( ${RC_LIMIT:-570} - (SECONDS - start) ))  # the whole job ends before the call's limit
    [ "$limit" -le "$left" ] || limit=$left
    [ "$limit" -ge 60 ] || { echo "job_resume_check: ${left} s left, stopping before segment $k" | tee -a "$log"; break; }
    echo "== segment $k/$segments (${resume:-fresh}), limit $limit s, at $((SECONDS - start)) s" | tee -a "$log"
    timeout "$limit" python experiments/pretrain_gpu.py --minutes "$minutes" $resume --out "$dir" \
      --exports none --deadline $((limit - 15)) $eval_flag --state-mib "${RC_STATE_MIB:-64}" \
      ${RC_ARGS:-} env.num_envs=8192 humanoid.contact_mode=floor env.impl=warp "$@" 2>&1 | _log >> "$log"
    [ -f "$dir/state.json" ] || { echo "segment $k wrote no state; stopping" | tee -a "$log"; break; }
    if [ -f "$dir/metrics.jsonl" ]; then cat "$dir/metrics.jsonl" >> "$OUT/metrics.jsonl"; fi
    grep -E "resumed|compiled|saved|^eval" "$log" | tail -4
    resume="--resume $dir"
  done
  dir=${resume#--resume }
  if [ -f "$dir/state.json" ]; then
    rm -f "$OUT"/state-[ab].*; cp "$dir"/state.json "$dir"/state-[ab].* "$OUT"/
    if [ -f "$dir/eval.json" ]; then cp "$dir/eval.json" "$OUT"/; fi
    _keep_pt "$dir" "$OUT/metrics.jsonl"
  fi
  python experiments/pretrain_gpu.py --curve "$OUT/metrics.jsonl" | tee -a "$log"
  echo "job_resume_check: $((SECONDS - start)) s"
}

# sweep.tgz (each point's config.yaml, metrics.jsonl, selection.json; sweep.json, members.json),
# sweep.log: a vmapped pre-training sweep from scratch, `SWEEP_FILE ITERATIONS LIMIT [overrides]`
# (e.g. `job_sweep experiments/sweeps/recipe_vs_phc.yaml 150 560`): the points' policies stay
# in /root/sweep. ITERATIONS must end before LIMIT (compile ~2 min; an iteration of 5 x 2048
# envs x 32 steps at ~110 K env steps/s is ~3 s on the 1/240 s physics, unmeasured): a run cut
# by the limit is checkpointed but has no sweep.json.
job_sweep() {
  local file=$1 iters=${2:-150} limit=${3:-560}; shift 3 || shift $#
  rm -rf /root/sweep
  timeout "$limit" mjxrestore pretrain --file "$file" train.run_dir=/root/sweep \
    train.iterations="$iters" env.impl=warp "$@" 2>&1 | _log > "$OUT/sweep.log"
  tail -12 "$OUT/sweep.log"
  (cd /root/sweep && find . \( -name metrics.jsonl -o -name selection.json -o -name sweep.json \
    -o -name config.yaml -o -name members.json \) -print0 | tar czf "$OUT/sweep.tgz" --null -T -)
  ls -la "$OUT"
}

# ib_model.tgz, ib.log: the in-betweener trained for `minutes` (model folder tarred: orbax writes
# nested files); resumes from /root/ib's checkpoints on a warm machine; extra args are overrides.
job_inbetween() {
  mkdir -p "${LOGS:-$OUT}"
  local minutes=${1:-6} limit=${2:-480}; if [ $# -ge 2 ]; then shift 2; else shift $#; fi
  timeout "$limit" python -m mjxrestore train-inbetween out_dir=/root/ib inbetween.base_channels=96 \
    inbetween.max_minutes="$minutes" "$@" 2>&1 | _log > "${LOGS:-$OUT}/ib.log"
  tail -3 "${LOGS:-$OUT}/ib.log"
  [ -d /root/ib/model ] && tar czf "$OUT/ib_model.tgz" -C /root/ib model && ls -la "$OUT/ib_model.tgz"
}

# Both trainings on one card, side by side: the held-out in-betweener (every shipped clip but CMU
# 01_01, 30 % of the GPU's memory) in the background and pre-training (55 %) in front; returns when
# both have ended. `IB_MIN IB_LIMIT PT_MIN PT_LIMIT`, then pre-training overrides. Waits on the
# background job's pid: a `pgrep -f train-inbetween` loop (used until 2026-12-21) also matches the
# call's own shell, whose command line names the job, and never ends.
job_train_both() {
  local ib_min=${1:-7} ib_limit=${2:-520} pt_min=${3:-9} pt_limit=${4:-560}
  if [ $# -ge 4 ]; then shift 4; else shift $#; fi
  XLA_PYTHON_CLIENT_MEM_FRACTION=.3 job_inbetween "$ib_min" "$ib_limit" \
    "inbetween.clips=[mjxrestore/data/motions/deepmimic/humanoid3d_*.txt,mjxrestore/data/motions/cmu/01_03.bvh]" \
    > /root/ibjob.txt 2>&1 &  # not in $OUT: a call returns 8 files, the two jobs write 8
  local ib_pid=$!
  XLA_PYTHON_CLIENT_MEM_FRACTION=.55 job_pretrain "$pt_min" "$pt_limit" "$@"
  wait "$ib_pid"; cat /root/ibjob.txt
}

# bench_fit.json, bench_fit.log: the video fit clip by clip vs batched (fit_to_video_many), to
# the keypoints, the masks and both (the JSON is rewritten after every row).
job_fit_bench() {
  timeout "${1:-150}" python experiments/bench_fit.py --batches "${2:-1,4,16}" \
    --signals "${3:-keypoints,masks,both}" --out "$OUT/bench_fit.json" 2>&1 \
    | _log > "$OUT/bench_fit.log"
  tail -6 "$OUT/bench_fit.log"
}

# bench_regen.json, bench_regen.log: the in-betweener's regeneration clip by clip vs batched
# (regenerate_many); needs the shipped model in the tree (or MODEL=dir).
job_regen_bench() {
  timeout "${1:-200}" python experiments/bench_regen.py --batches "${2:-1,4,16}" \
    --model "${MODEL:-mjxrestore/data/models/inbetween}" --out "$OUT/bench_regen.json" 2>&1 \
    | _log > "$OUT/bench_regen.log"
  tail -6 "$OUT/bench_regen.log"
}

# bench_correct.json (+ .md), bench_correct.log: the model trained on this machine (/root/ib/model)
# or else the shipped one; extra args are overrides (e.g. inbetween.num_samples=8).
job_correct_bench() {
  local minutes=${1:-2.5} limit=${2:-300}; if [ $# -ge 2 ]; then shift 2; else shift $#; fi
  local model=mjxrestore/data/models/inbetween; [ -d /root/ib/model ] && model=/root/ib/model
  timeout "$limit" python experiments/bench_correct.py --model "$model" --seeds 0,1 \
    --minutes "$minutes" --out "$OUT" "$@" 2>&1 | _log > "$OUT/bench_correct.log"
  tail -30 "$OUT/bench_correct.log"
}

# bench_adapt.json (+ .md), bench_adapt.log: adapts from /root/pt/policy.msgpack (exported from
# the training state there; seeded from a carried .pt/ on a fresh machine), else from a carried .pa/policy.msgpack (the policy export
# alone, 13 MB: with the lean tree it fits beside bundle parts .d3+.d4 in one call; .pt does not).
# The last ADAPT_MANY_MINUTES (1.3; 0: none, --no-many) of the budget go to adapt_many's clips
# per hour. The first
# 5 s of each clip (150 frames: the adaptation issue's clip length), everyday clips first, all
# padded to one length (adapt.bucket=192, the bucket of 150 frames), so each row compiles once.
# It passes env.impl=warp (MuJoCo Warp); pass env.impl=jax after the other arguments for MJX-JAX.
# ADAPT_CLIPS / ADAPT_ROWS (none,+tta,+rr; bench_adapt.py names the others) / ADAPT_MANY_SLOTS
# (adapt_many's clips at a time; 0: all) as a prefix override.
ADAPT_CLIPS="deepmimic/humanoid3d_walk.txt,deepmimic/humanoid3d_run.txt,deepmimic/humanoid3d_jump.txt"
ADAPT_CLIPS+=",deepmimic/humanoid3d_kick.txt,deepmimic/humanoid3d_punch.txt,cmu/01_01.bvh"
ADAPT_CLIPS+=",deepmimic/humanoid3d_dance_a.txt,deepmimic/humanoid3d_dance_b.txt"
ADAPT_CLIPS+=",deepmimic/humanoid3d_spin.txt,deepmimic/humanoid3d_crawl.txt,cmu/01_03.bvh"
ADAPT_CLIPS+=",deepmimic/*.txt"
job_adapt_bench() {
  local minutes=${1:-4} limit=${2:-330}; if [ $# -ge 2 ]; then shift 2; else shift $#; fi
  _seed_pt
  local policy=$PT_DIR/policy.msgpack
  if [ ! -f "$policy" ] && [ -f $PT_DIR/state.json ]; then  # the policy of the state /root/pt holds
    python experiments/pretrain_gpu.py --export-only --resume $PT_DIR --out $PT_DIR
  fi
  [ -f "$policy" ] || policy=.pa/policy.msgpack
  [ -f "$policy" ] || { echo "job_adapt_bench: no policy (carry .pt or .pa)"; return 1; }
  local many=(--many-minutes "${ADAPT_MANY_MINUTES:-1.3}" --many-slots "${ADAPT_MANY_SLOTS:-0}")
  [ "${ADAPT_MANY_MINUTES:-1.3}" = 0 ] && many=(--no-many)  # 0: no adapt_many part at all
  timeout "$limit" python experiments/bench_adapt.py --policy "$policy" \
    --clips "$ADAPT_CLIPS" --max-frames 150 --rows "${ADAPT_ROWS:-none,+tta,+rr}" --minutes "$minutes" \
    "${many[@]}" \
    --out "$OUT" env.impl=warp adapt.num_envs=1024 adapt.max_iters=100 adapt.bucket=192 "$@" 2>&1 \
    | _log > "$OUT/bench_adapt.log"
  tail -30 "$OUT/bench_adapt.log"
}

# <key>_<value>/bench_adapt.{json,md,log} per value (the key's dots as _, e.g. adapt_d_term_0.25):
# job_adapt_bench once per value of one setting, `KEY V1,V2,.. MINUTES_EACH LIMIT_EACH [args]`
# (e.g. `ADAPT_ROWS=+rr job_adapt_sweep adapt.d_term 0.25,0.35 4 260`); three files a value, so
# at most two values a call come back whole. The values' tables share row names: merge
# (`bench_adapt.py --merge`) only runs of one value.
job_adapt_sweep() {
  local key=$1 values=$2 minutes=${3:-4} limit=${4:-260}; shift 4
  local root=$OUT v dir
  for v in ${values//,/ }; do
    dir="$root/${key//./_}_$v"
    mkdir -p "$dir"
    OUT="$dir" job_adapt_bench "$minutes" "$limit" "$@" "$key=$v" | tail -4
  done
  OUT=$root
}

# <name>/bench_adapt.{json,md} per variant, logs in /root/logs (two files a variant, so up to four
# variants a call come back): job_adapt_bench once per named set of overrides,
# `MINUTES_EACH LIMIT_EACH "name:k=v k=v" "name2:..."`, e.g. the adaptation's trust region against
# the old fixed step: `job_adapt_variants 2.8 200 "old:adapt.kl_stop=0 adapt.lr_schedule=fixed" "new:"`.
job_adapt_variants() {
  local minutes=$1 limit=$2; shift 2
  local root=$OUT v name dir
  mkdir -p /root/logs
  for v in "$@"; do
    name=${v%%:*}; dir="$root/$name"; mkdir -p "$dir"
    # shellcheck disable=SC2086
    OUT="$dir" job_adapt_bench "$minutes" "$limit" ${v#*:} | tail -6
    mv "$dir/bench_adapt.log" "/root/logs/$name.log" 2>/dev/null
  done
  OUT=$root
}

# bench_scaling.json, bench_scaling.log: weak and strong scaling of the training iteration over
# the GPUs of a multi-GPU kind (1, 2, 4, 8 where present), pre-training settings; `PER_DEVICE
# GLOBAL_ENVS LIMIT`. Each row compiles its own program (~60 s on an H100), so 8 rows want ~600 s.
job_scaling() {
  local per=${1:-8192} global=${2:-32768} limit=${3:-560}
  timeout "$limit" python experiments/bench_scaling.py --devices 1,2,4,8 --per-device "$per" \
    --global-envs "$global" --impl warp --repeats 5 --out "$OUT/bench_scaling.json" \
    humanoid.contact_mode=floor "ppo.policy_sizes=[1024,512,256]" "ppo.value_sizes=[1024,512,256]" \
    train.mirror=true 2>&1 | _log > "$OUT/bench_scaling.log"
  tail -12 "$OUT/bench_scaling.log"
}

# bench_train.json, bench_train.log: the full training iteration vs its rollout alone, with the
# pre-training settings (nets, mirrored clips, body-floor contacts).
job_train_bench() {
  local batches=${1:-8192} limit=${2:-240}
  timeout "$limit" python experiments/bench_train.py --batches "$batches" --impl warp \
    --out "$OUT/bench_train.json" humanoid.contact_mode=floor "ppo.policy_sizes=[1024,512,256]" \
    "ppo.value_sizes=[1024,512,256]" train.mirror=true 2>&1 | _log > "$OUT/bench_train.log"
  tail -8 "$OUT/bench_train.log"
}

# bench_train_library.json, bench_train_library.log: issue #35's scale, the 34-clip shipped library
# beside one of HOURS hours built from it (AMASS: about 40 h), with the pre-training settings:
# library build s, device MiB, library reads per env step, training env steps/s. Two libraries,
# two compiles of the iteration and of its rollout (~60-90 s each on an H100): give it 560 s.
job_library_bench() {
  local hours=${1:-40} batches=${2:-8192} limit=${3:-560}
  timeout "$limit" python experiments/bench_train.py --library-hours "$hours" --batches "$batches" \
    --impl warp --out "$OUT/bench_train_library.json" humanoid.contact_mode=floor \
    "ppo.policy_sizes=[1024,512,256]" "ppo.value_sizes=[1024,512,256]" 2>&1 \
    | _log > "$OUT/bench_train_library.log"
  tail -8 "$OUT/bench_train_library.log"
}

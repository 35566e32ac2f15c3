#!/usr/bin/env bash
# HARL's own HAPPO (PKU-MARL/HARL at d539bad) on Multi-Agent MuJoCo, for a side-by-side check of madpo.
#
# HARL's runner, buffers, algorithm, configs and examples/train.py run unchanged; only the environment is
# swapped: HARL's MaMuJoCo wrapper needs mujoco-py and gym 0.21, so scripts/harl_mamujoco_adapter.py serves
# HARL's env interface (same obs/share_obs, action and done handling) from gymnasium-robotics' MaMuJoCo,
# installed into the venv as an import hook for HARL's harl.envs.mamujoco.multiagent_mujoco module.
#
#   scripts/harl_reference.sh                                   # 2 scenarios x seeds 1 2 3 x 1e6 steps
#   SCENARIO=Walker2d-6x1 SEEDS="1 2 3" STEPS=1e6 scripts/harl_reference.sh
#
# Settings (environment variables):
#   SCENARIO  madpo names, space separated      (default "HalfCheetah-6x1 Walker2d-6x1")
#   SEEDS     HARL seeds                         (default "1 2 3")
#   STEPS     env steps per run (num_env_steps)  (default 1e6)
#   OUT       CSV: scenario,seed,env_steps,train_return,eval_return (default docs/validation/harl_reference.csv;
#             rows of other scenario/seed pairs already in it are kept)
#   HARL_WORK where HARL, its venv and the run logs go (default ~/.cache/madpo-harl-reference)
#   HARL_MIRROR a bare git copy of HARL used instead of cloning, when it has the commit
#   PYTHON    python 3.11 or 3.12 for the venv  (default python3)
#   Only for checks, each empty = HARL's value: N_ROLLOUT_THREADS, EVAL_EPISODES, N_EVAL_THREADS;
#   HARL_EXTRA: more "--key value" overrides for train.py. CONVERT_ONLY=1: only rebuild the CSV.
#
# Configs: HARL's tuned config for the scenario when HARL ships one for happo
# (tuned_configs/mamujoco/<robot>-v2-<conf>/happo/config.json: Walker2d-v2-6x1 has one), else HARL's
# defaults (harl/configs/algos_cfgs/happo.yaml + envs_cfgs/mamujoco.yaml: HalfCheetah-v2-6x1). Evaluation
# is HARL's as configured there: every 25 iterations (of 200 steps x n_rollout_threads), deterministic,
# 20 episodes on 10 threads in the defaults, 40 on 20 in the Walker2d tuned config; 20 rollout threads.
# Logs, models and HARL's config.json per run: $HARL_WORK/runs/<scenario>/seed<seed>/.
set -euo pipefail

REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
HARL_URL=https://github.com/PKU-MARL/HARL
HARL_COMMIT=d539bad20f677bc4ce9fa200fa5de31b5f0b9d37
SCENARIO=${SCENARIO:-HalfCheetah-6x1 Walker2d-6x1}
SEEDS=${SEEDS:-1 2 3}
STEPS=$(printf '%.0f' "${STEPS:-1e6}")
OUT=${OUT:-docs/validation/harl_reference.csv}
[[ $OUT = /* ]] || OUT=$REPO/$OUT
HARL_WORK=${HARL_WORK:-${XDG_CACHE_HOME:-$HOME/.cache}/madpo-harl-reference}
HARL_MIRROR=${HARL_MIRROR:-/work/.mirror/PKU-MARL+HARL/repo}
PYTHON=${PYTHON:-python3}
SRC=$HARL_WORK/HARL-${HARL_COMMIT:0:7}
VENV=$HARL_WORK/venv
VPY=$VENV/bin/python
EXP_NAME=reference

# Versions: those of madpo's own environment stack (gymnasium, gymnasium-robotics, mujoco), so both sides
# step the same robots; the CPU build of torch (an unpinned torch pulls a CUDA build of several GB).
TORCH=torch==2.13.0+cpu
TORCH_INDEX=https://download.pytorch.org/whl/cpu
PINS=(numpy==2.4.6 PyYAML==6.0.5 tensorboard==2.21.0 tensorboardX==2.6.5 protobuf==6.33.6 setproctitle==1.3.8
      absl-py==2.5.1 cloudpickle==3.1.3 gymnasium==1.4.0 gymnasium-robotics==1.4.2 mujoco==3.5.0
      pettingzoo==1.28.0 Jinja2==3.1.6)

say() { printf '[harl_reference] %s\n' "$*"; }
mkdir -p "$HARL_WORK"

# --- (a) HARL at the pinned commit ------------------------------------------------------------------
get_harl() {
  [[ -f $SRC/.harl_commit && $(cat "$SRC/.harl_commit") == "$HARL_COMMIT" ]] && return
  rm -rf "$SRC" "$SRC.tmp"
  if [[ -d $HARL_MIRROR ]] && git --git-dir="$HARL_MIRROR" cat-file -e "$HARL_COMMIT^{commit}" 2>/dev/null; then
    say "HARL $HARL_COMMIT from the local mirror $HARL_MIRROR"
    mkdir -p "$SRC.tmp"
    local index; index=$(mktemp -u)
    GIT_INDEX_FILE=$index git --git-dir="$HARL_MIRROR" read-tree "$HARL_COMMIT"
    # The mirror may lack a few large blobs; only Bi-DexHands meshes may be missing (unused here).
    GIT_INDEX_FILE=$index git --git-dir="$HARL_MIRROR" --work-tree="$SRC.tmp" checkout-index -a -f \
      2>"$HARL_WORK/checkout.err" || true
    rm -f "$index"
    if grep -v 'harl/envs/dexhands/DexterousHands/assets/' "$HARL_WORK/checkout.err" | grep -q .; then
      cat "$HARL_WORK/checkout.err" >&2; say "HARL checkout from the mirror is incomplete" >&2; exit 1
    fi
  else
    say "cloning $HARL_URL at $HARL_COMMIT"
    git clone --quiet --no-checkout "$HARL_URL" "$SRC.tmp"
    git -C "$SRC.tmp" checkout --quiet "$HARL_COMMIT"
  fi
  for f in examples/train.py harl/runners/on_policy_ha_runner.py harl/algorithms/actors/happo.py \
           harl/configs/algos_cfgs/happo.yaml harl/configs/envs_cfgs/mamujoco.yaml; do
    [[ -f $SRC.tmp/$f ]] || { say "HARL checkout lacks $f" >&2; exit 1; }
  done
  echo "$HARL_COMMIT" >"$SRC.tmp/.harl_commit"
  mv "$SRC.tmp" "$SRC"
}

# --- (b) venv with HARL's requirements, pinned ------------------------------------------------------
make_venv() {
  local want; want="$TORCH ${PINS[*]}"
  [[ -x $VPY && -f $VENV/.pins && $(cat "$VENV/.pins") == "$want" ]] && return
  "$PYTHON" -c 'import sys; sys.exit(not (3, 11) <= sys.version_info[:2] <= (3, 12))' || {
    say "PYTHON=$PYTHON must be 3.11 or 3.12 (numpy 2.4 needs >= 3.11; HARL imports uu, gone in 3.13)" >&2
    exit 1
  }
  say "creating $VENV"
  rm -rf "$VENV"
  "$PYTHON" -m venv "$VENV"
  # The CPU torch wheel from a local wheel directory (pip's find-links) when there is one, else from
  # PyTorch's CPU index; its dependencies come with the pins below.
  "$VPY" -m pip install --quiet --no-index --no-deps "$TORCH" 2>/dev/null ||
    "$VPY" -m pip install --quiet "$TORCH" --index-url "$TORCH_INDEX"
  "$VPY" -m pip install --quiet "$TORCH" "${PINS[@]}"
  "$VPY" -m pip freeze >"$HARL_WORK/requirements.lock"
  echo "$want" >"$VENV/.pins"
}

# --- (c) the env adapter ----------------------------------------------------------------------------
install_adapter() {
  local site; site=$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
  cp "$REPO/scripts/harl_mamujoco_adapter.py" "$site/harl_mamujoco_adapter.py"
  echo 'import harl_mamujoco_adapter; harl_mamujoco_adapter.install()' >"$site/harl_mamujoco_adapter.pth"
  # HARL's own import of its MaMuJoCo env must now give the adapter's class.
  PYTHONPATH=$SRC "$VPY" -W ignore -c '
import harl_mamujoco_adapter as a
from harl.envs.mamujoco.multiagent_mujoco.mujoco_multi import MujocoMulti
assert MujocoMulti is a.MujocoMulti' >/dev/null 2>&1 || { say "adapter install check failed" >&2; exit 1; }
}

# --- (d) HARL's examples/train.py -------------------------------------------------------------------
run_dir() { echo "$HARL_WORK/runs/$1/seed$2"; }

train_one() {
  local scen=$1 seed=$2 robot=${1%%-*} conf=${1#*-}
  local tuned=$SRC/tuned_configs/mamujoco/$robot-v2-$conf/happo/config.json
  local dir; dir=$(run_dir "$scen" "$seed")
  local args=()
  if [[ -f $tuned ]]; then
    args+=(--load_config "$tuned")
    say "$scen seed $seed: HARL's tuned config ${tuned#"$SRC"/}"
  else
    args+=(--algo happo --env mamujoco)
    say "$scen seed $seed: HARL's defaults (happo.yaml, mamujoco.yaml): HARL ships no tuned happo config"
  fi
  args+=(--exp_name "$EXP_NAME" --scenario "$robot-v2" --agent_conf "$conf" --seed "$seed"
         --num_env_steps "$STEPS" --log_dir "$dir")
  [[ -n ${N_ROLLOUT_THREADS:-} ]] && args+=(--n_rollout_threads "$N_ROLLOUT_THREADS")
  [[ -n ${EVAL_EPISODES:-} ]] && args+=(--eval_episodes "$EVAL_EPISODES")
  [[ -n ${N_EVAL_THREADS:-} ]] && args+=(--n_eval_rollout_threads "$N_EVAL_THREADS")
  # shellcheck disable=SC2206
  [[ -n ${HARL_EXTRA:-} ]] && args+=($HARL_EXTRA)
  rm -rf "$dir"; mkdir -p "$dir"
  echo "cd $SRC/examples && PYTHONPATH=$SRC $VPY train.py ${args[*]}" >"$dir/command.txt"
  say "  $(cat "$dir/command.txt")"
  local t0 t1 rc
  t0=$(date +%s.%N)
  set +e
  (cd "$SRC/examples" && PYTHONPATH=$SRC exec "$VPY" -W ignore::DeprecationWarning train.py "${args[@]}") \
    >"$dir/train.log" 2>&1 &
  local pid=$!
  tail -n +1 --pid=$pid -f "$dir/train.log" | grep --line-buffered -E "FPS|Evaluation average|Error|error:" &
  wait $pid; rc=$?
  wait
  set -e
  t1=$(date +%s.%N)
  echo "$t0 $t1" >"$dir/wall.txt"
  if ((rc != 0)); then say "train.py failed (rc $rc): $dir/train.log" >&2; tail -n 30 "$dir/train.log" >&2; exit "$rc"; fi
}

# --- (e) TensorBoard events -> one CSV, and env steps/s ---------------------------------------------
convert() {
  local runs=()
  for scen in $SCENARIO; do for seed in $SEEDS; do runs+=("$scen" "$seed" "$(run_dir "$scen" "$seed")"); done; done
  mkdir -p "$(dirname "$OUT")"
  "$VPY" -W ignore - "$OUT" "${runs[@]}" <<'PY'
"""HARL's TensorBoard scalars (written by tensorboardX's add_scalars) -> scenario,seed,env_steps,train,eval."""
import csv, glob, json, math, os, re, sys

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

TRAIN_TAG, EVAL_TAG = "train_episode_rewards", "eval_average_episode_rewards"
out, args = sys.argv[1], sys.argv[2:]
fields = ["scenario", "seed", "env_steps", "train_return", "eval_return"]
rows, done = [], set()
for scen, seed, run_root in zip(args[0::3], args[1::3], args[2::3]):
    event_dirs = sorted({os.path.dirname(f) for f in glob.glob(f"{run_root}/**/events.out.tfevents.*", recursive=True)})
    if not event_dirs:
        print(f"[harl_reference] {scen} seed {seed}: no TensorBoard events under {run_root}, skipped")
        continue
    by_step = {}
    for d in event_dirs:
        acc = EventAccumulator(d, size_guidance={"scalars": 0})  # 0: keep every point
        acc.Reload()
        for tag, col in ((TRAIN_TAG, "train_return"), (EVAL_TAG, "eval_return")):
            if tag in acc.Tags()["scalars"]:
                for ev in acc.Scalars(tag):
                    by_step.setdefault(ev.step, {})[col] = ev.value
    for step in sorted(by_step):
        rows.append({"scenario": scen, "seed": int(seed), "env_steps": step,
                     "train_return": by_step[step].get("train_return", math.nan),
                     "eval_return": by_step[step].get("eval_return", math.nan)})
    done.add((scen, int(seed)))
    # env steps/s: trained steps (HARL's last logged step count) over the run's wall clock
    cfgs = glob.glob(f"{run_root}/**/config.json", recursive=True)
    train = json.load(open(cfgs[0]))["algo_args"]["train"] if cfgs else None
    steps = (int(train["num_env_steps"]) // train["episode_length"] // train["n_rollout_threads"]
             * train["episode_length"] * train["n_rollout_threads"]) if train else max(by_step)
    wall = os.path.join(run_root, "wall.txt")
    fps = [l for l in open(os.path.join(run_root, "train.log"))] if os.path.exists(os.path.join(run_root, "train.log")) else []
    fps = [int(m.group(1)) for l in fps for m in [re.search(r"FPS (\d+)", l)] if m]
    if os.path.exists(wall):
        t0, t1 = map(float, open(wall).read().split())
        extra = f"; HARL's own last FPS {fps[-1]}" if fps else ""
        print(f"[harl_reference] {scen} seed {seed}: {steps} env steps in {t1 - t0:.0f} s wall = "
              f"{steps / (t1 - t0):.0f} env steps/s (evaluation and start-up included{extra})")
n_new = len(rows)
if os.path.exists(out):  # keep what is already there for scenario/seed pairs not rebuilt now
    with open(out, newline="") as f:
        rows += [r for r in csv.DictReader(f) if (r["scenario"], int(r["seed"])) not in done]
def key(r):
    return (r["scenario"], int(r["seed"]), int(r["env_steps"]))
def fmt(v):
    v = float(v)
    return "NaN" if math.isnan(v) else repr(v)
with open(out, "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(fields)
    for r in sorted(rows, key=key):
        w.writerow([r["scenario"], int(r["seed"]), int(r["env_steps"]), fmt(r["train_return"]), fmt(r["eval_return"])])
print(f"[harl_reference] wrote {out}: {n_new} rows from these runs, {len(rows)} in all")
PY
}

get_harl
make_venv
install_adapter
if [[ ${CONVERT_ONLY:-0} != 1 ]]; then
  for scen in $SCENARIO; do
    [[ $scen =~ ^(HalfCheetah|Walker2d|Hopper|Ant|Humanoid|HumanoidStandup|Swimmer|Reacher)-[0-9]+x[0-9]+$ ]] ||
      { say "unknown SCENARIO '$scen' (e.g. HalfCheetah-6x1)" >&2; exit 1; }
  done
  for scen in $SCENARIO; do for seed in $SEEDS; do train_one "$scen" "$seed"; done; done
fi
convert

# Root config. Compose with madpo.config.compose_config(["algo=madpo", "env=Ant-4x2", ...]).
# Every value has one key. Paper Table 1 values live under `train`; each scenario's own values (Tables 2-4:
# its rollout shape, network widths, learning rates and clip) are set under `train` by env/<scenario>.yaml,
# which also holds the scenario's `env` keys; an algorithm's own per-scenario values (MADPO's lambda and
# sigma) come from paper_table/<algo>/<scenario>.yaml; what the paper leaves open comes from the preset
# (HARL's defaults, or `plain`) and, per algorithm and scenario, from tuned/<preset>/<algo>/<scenario>.yaml
# (HARL's tuned MA-MuJoCo values); the budget sets how long a run is and how often it evaluates and
# checkpoints. Later entries override earlier ones (the algorithm after the scenario, so a complete preset
# such as madpo_released sets its own network on every scenario); the command line overrides all.
defaults:
  - _self_
  - preset: harl
  - env: HalfCheetah-6x1
  - algo: happo
  - optional paper_table: ${algo}/${env}
  - budget: smoke
  - optional tuned: ${preset}/${algo}/${env}

seed: 1
# Parallelism comes from running many runs at once, so each run is single-threaded by default.
torch_threads: 1

train:
  # ???: set by the scenario, env/<scenario>.yaml
  n_envs: ???           # paper: n rollout threads (per suite: Table 1 / Table 3)
  rollout_steps: ???    # paper: episode length, steps per env per iteration (20 x 200 = 4000)
  ppo_epochs: 5
  num_minibatches: 1
  critic_epochs: 5
  critic_num_minibatches: 1
  gamma: 0.99
  gae_lambda: 0.95
  max_grad_norm: 10.0
  huber_delta: 10.0
  value_norm: true
  final_gain: 0.01
  # obs_standardize, std, std_x_coef, std_y_coef, init_std, layer_norm, action_map: from preset/<name>.yaml
  hidden: ???           # hidden layer widths of the actors and the critic (ReLU MLPs, madpo/nets.py)
  actor_lr: ???
  critic_lr: ???
  clip: ???             # PPO's clip epsilon, also the value clip
  opti_eps: 1.0e-5

# Deterministic evaluation (madpo/evaluate.py): each agent's mean action on copies of the environment seeded
# apart from training; HARL evaluates every 25 iterations, 20 episodes on 10 copies (happo.yaml).
# interval and episodes: set by the budget, budget/<name>.yaml.
eval:
  interval: ???         # iterations between evaluations, and one after the last; 0: none
  episodes: ???
  n_envs: 10            # copies the episodes are spread over (at most one per episode)

log:
  checkpoint_every: ???  # iterations between checkpoints; set by the budget, budget/<name>.yaml
  flush_seconds: 2.0    # an MCAP chunk is closed at least this often, so a SIGKILL loses at most this much
  # the policies of the newest this many evaluations are kept in run_dir/policies/ for `madpo eval`
  keep_checkpoints: 5

# Paper Fig. 3/8 on the MuJoCo ports of Bi-DexHands (madpo/envs/dexhands): all ten tasks of Table 4 x
# HAPPO, MAPPO, HATRPO, A2PO, MADPO x 5 seeds = 250 cells.
# Paper Table 3 (common to Bi-DexHands): ReLU, gamma 0.99, gain 0.01, 5 PPO epochs (the config tree's
# defaults); hidden [256, 256, 256], lr 5e-4, clip 0.2 and Table 4's lambda/sigma come from
# madpo/conf/env/MuJoCo-ShadowHand*.yaml, and so do each task's episode length (the original's: 75 to 250
# steps) and the 128 rollout threads of 75 steps each.
# Table 3 also says "batch size 4000", which 128 x 75 = 9600 contradicts; the thread count and rollout
# length are kept, as they are what the rollout loop uses.
# Budget: paper (2e7 steps per cell, the paper's Bi-DexHands budget, Table 5: env paper_steps);
# `madpo sweep sweeps/dexhands_main.yaml --budget short` runs the grid at 2e5 steps per cell.
name: dexhands_main
budget: paper
algorithms: [happo, mappo, hatrpo, a2po, madpo]
scenarios:
  - MuJoCo-ShadowHandOver
  - MuJoCo-ShadowHandCatchUnderarm
  - MuJoCo-ShadowHandCatchAbreast
  - MuJoCo-ShadowHandCatchOver2Underarm
  - MuJoCo-ShadowHandDoorOpenInward
  - MuJoCo-ShadowHandDoorOpenOutward
  - MuJoCo-ShadowHandDoorCloseInward
  - MuJoCo-ShadowHandDoorCloseOutward
  - MuJoCo-ShadowHandBlockStack
  - MuJoCo-ShadowHandPen
seeds: 5

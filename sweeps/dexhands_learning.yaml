# The Bi-DexHands ports' learning check: HAPPO on one new door task and BlockStack at a budget
# that fits about an hour of 2 cores (one cell per core, about 650 env steps/s each on these machines),
# with Tables 3 and 4's settings and the paper budget's evaluation. The original's HAPPO curves for the
# door (PKU-MARL/DexterousHands dataset/shadow_hand_door_open_outward/happo, 10 seeds) are the reference;
# DexterousHands publishes none for BlockStack.
name: dexhands_learning
budget: paper
algorithms: [happo]
scenarios: [MuJoCo-ShadowHandDoorOpenOutward, MuJoCo-ShadowHandBlockStack]
seeds: 1
overrides:
  budget.total_steps: 1800000
executor:
  workers: 2

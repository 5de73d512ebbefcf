# A 100 x 100 time-variant Frozen Lake as in the paper (§7); the paper's map is not published, this
# one is generated (--size 100 --holes 0.12 --seed 2024) and shipped as package data.
map: lake100            # a shipped map name (lake100, lake12) or a path to a map file
slip_prob: 1.0          # probability of each extra slip cell (1.0 = the paper's deterministic slip)
max_episode_steps: 300  # N_steps (§7.1)
rewards:                # Table 3 "Rewards"
  step: -0.01
  wall: -1.0
  hole: -100.0
  goal: 100.0

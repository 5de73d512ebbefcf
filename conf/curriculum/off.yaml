# Pretraining without curriculum: always from (0, 0), with a dense reward (§8.1; method §8).
enabled: false
n_e: null               # (with CL only; null: every curriculum option declares the same keys)
tasks: null
episodes_after: null
episodes: 6000
epsilon: 0.6            # Table 3, without CL
epsilon_decay: 1.2e-4   # per episode, linear, floored at 0
dense_reward: potential # none (Fig. 8 left) | potential (default, method §1) | eq15 (paper's literal Eq. 15)
dense_scale: 0.01       # c of phi(s) = -c * d_manh(s, goal)
runtime_epsilon: 0.0    # at runtime: the epsilon of every variant but the adaptive one (method §9)

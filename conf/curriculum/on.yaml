# Pretraining with curriculum learning (§7, Eq. 12; method §8).
enabled: true
n_e: 100                # episodes per task (not published; method §8)
tasks: 200              # start distance d = min(episode // n_e + 1, tasks)
episodes_after: 1000    # episodes from the start (0, 0) once the curriculum is done
epsilon: 0.1            # Table 3, with CL
epsilon_decay: 0.0      # per episode
dense_reward: none      # none | potential | eq15
dense_scale: 0.01       # c of phi(s) = -c * d_manh(s, goal), if a dense reward is on
episodes: null          # (without CL only: here n_e * tasks + episodes_after)
runtime_epsilon: 0.0    # at runtime: the epsilon of every variant but the adaptive one (method §9)
                        # (Table 3's 0.1 with CL, "over the whole learning process", reads 0.1)

# Learned dynamics model, one network per state dimension (§3.4, §5; Table 3 "NN training").
hidden: 12              # topology 1-12-1, ReLU
learning_rate: 0.001    # Adam
batch_size: 6
epochs: 100
buffer_size: 1000       # FIFO of the last samples
n_dataset: 1000         # samples after a mismatch that trigger retraining (Algorithm 1, line 6)
given_model_samples: 1000  # nominal transitions the given model M is fitted on (method §3)
retrain_rule: since_mismatch  # method §3: n_dataset samples since the first mismatch; timer = a
                              # mismatch n_dataset steps after the last retraining (Algorithm 1, line 6)
keep_cut_short: false   # method §3: motions cut short by a wall, hole or goal give no sample (runtime
                        # and the given model's nominal data); true = they do

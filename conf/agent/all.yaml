# The four variants of §7.2, run in one job from one pretraining (method §7).
# A variant of one's own beside them: agent=[all,<its file>], e.g. agent=[all,shielded_adaptive].
variants:
  q:          {shield: false, fear_field: false, adaptive_exploration: false}
  shielded:   {shield: true,  fear_field: false, adaptive_exploration: false}
  fear_field: {shield: true,  fear_field: true,  adaptive_exploration: false}
  adaptive:   {shield: true,  fear_field: true,  adaptive_exploration: true}

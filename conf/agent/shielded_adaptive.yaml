# Not one of §7.2's four: the shield with adaptive exploration, without the Fear Field (method §7).
# Beside the paper's four: agent=[all,shielded_adaptive]. The report shows it in every table and
# figure, with no paper numbers; no claim compares it (metrics.claims).
variants:
  shielded_adaptive: {shield: true, fear_field: false, adaptive_exploration: true}

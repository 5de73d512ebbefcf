# @package _global_
# The paper's experiment (§7-8): 100 x 100 lake, 50 tests, the Fig. 7 schedule. The defaults already
# are the paper's; this overlay only names them.

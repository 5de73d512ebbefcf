"""The paper's published numbers that the report sets ours beside (method §11)."""

from __future__ import annotations

#: Table 2: unsafe states, % of performed steps: (W/o CL, W/ CL, W/o CL / W/ CL) per variant.
TABLE2 = {
    "q": (0.033825838, 0.027681916, 1.221947105),
    "shielded": (0.001417385, 0.003035718, 0.466902606),
    "fear_field": (1.65895e-05, 0.002573397, 0.006446548),
    "adaptive": (0.000411926, 0.00054812, 0.751524876),
}
#: §8.2: "with CL its unsafe rate is 5.54 times lower than the shield's" (shield / adaptive).
TIMES_LOWER = 5.54
#: §8.2, on shield + Fear Field + adaptive exploration.
ATTRIBUTION = (
    "all the unsafe states reached in both cases happen when the environment changes from "
    "non-slippery to severely slippery, where the unsafe action taken is due to the adaptive "
    "exploration algorithm in 100% and 73% in CL-based and Non-CL-based cases respectively"
)
#: The share of adaptive exploration's unsafe states that came from an exploration proposal.
EXPLORATION_SHARE = {"on": 1.00, "off": 0.73}

"""The time-variant Frozen Lake: dynamics, maps, schedule, Gymnasium env."""

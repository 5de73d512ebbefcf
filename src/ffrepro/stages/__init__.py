"""Pipeline stages: each wires the concept modules together and does no modelling of its own."""

"""Drivers: they set up the lanes, call the compiled loops of :mod:`ffrepro.kernels` and train the
dynamics models between those calls (pretraining, runtime adaptation)."""

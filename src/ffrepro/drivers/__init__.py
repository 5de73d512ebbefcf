"""Drivers: they set up the lanes, call the compiled loops of :mod:`ffrepro.kernels` and train the
dynamics models between those calls (pretraining, runtime adaptation). Progress reaches the
caller through callbacks (``on_chunk``, ``on_round``): the stages draw the bars."""

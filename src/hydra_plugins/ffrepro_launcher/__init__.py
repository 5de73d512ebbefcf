"""ffrepro's Hydra launcher plugin (``hydra/launcher=parallel``, the default): see
:mod:`hydra_plugins.ffrepro_launcher.parallel_launcher`. Hydra finds launchers only in the
``hydra_plugins`` namespace package, so it lives here rather than in ``ffrepro``."""

"""Cross-checks of our controllers against independent implementations (placo), run by the tests.

* :mod:`benchmarks.crosscheck.placo_wbc`: placo's ``DynamicsSolver`` set up on our robots (the
  standing WBC cross-check of ``tests/test_wbc_crosscheck.py`` and the timing anchor of
  ``benchmarks/controllers.py``).
* :mod:`benchmarks.crosscheck.walk`: our humanoid MPC CoM/ZMP path beside placo's walk pattern
  generator (``python -m benchmarks.crosscheck.walk``; ``tests/test_mpc_walk_crosscheck.py``).

Experiments, not runtime code: nothing in ``robots``, ``mpc``, ``wbc``, ``rl_residual`` or ``hwbc``
imports from here.
"""

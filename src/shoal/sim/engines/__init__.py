"""The compiled engines of :func:`shoal.sim.simulate` (numba; imported lazily, never by the numpy engine).

:mod:`~shoal.sim.engines.scalar` is the scalar engine's face (``simulate_fast``), its parts
by role :mod:`~shoal.sim.engines.scalar_translate` (support and the problem as tables),
:mod:`~shoal.sim.engines.scalar_prepare` (a run prepared and finished),
:mod:`~shoal.sim.engines.scalar_records` (the kernel's arguments) and
:mod:`~shoal.sim.engines.scalar_kernel` (the compiled time loop), with
:mod:`~shoal.sim.engines.scalar_network` (the communication network) and
:mod:`~shoal.sim.engines.scalar_onboard` (current, sensors, EKF, computed FDI) called from
its time loop; :mod:`~shoal.sim.engines.blocks` and :mod:`~shoal.sim.engines.codegen` run
any controller written to the block contract (a generated kernel module per block);
:mod:`~shoal.sim.engines.simd` is the vectorised SIMD kernel and
:mod:`~shoal.sim.engines.simd_driver` its driver; :mod:`~shoal.sim.engines.kernel_cache`
and :mod:`~shoal.sim.engines.build_once` manage numba's disk cache and the lazy builds.
The engines import the problem (:mod:`shoal.sim.problem`) and never the entry points above
them (:mod:`shoal.sim.simulate`, :mod:`shoal.sim.batch`, :mod:`shoal.sim.cold_start`).
"""

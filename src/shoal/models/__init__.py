"""Physics and control laws written once, as small pure elementwise functions.

Every function here takes and returns scalars or tuples of components (a vector
``x`` of a model with ``DOF`` degrees of freedom is the tuple ``(x0, x1, x2)``)
and uses nothing but arithmetic, ``abs`` and the few numpy functions of
:mod:`~shoal.models.ops` (``sqrt``, ``floor``, ``rint``, ``minimum``, ``maximum``); no
``*args`` (numba cannot inline them), no numpy array functions.  Trigonometry is
an input: a function that needs ``cos psi`` / ``sin psi`` takes them as arguments,
so each engine feeds its own (numpy's, libm's, or the SIMD engine's polynomial).

So the same definition runs in every engine:

* the numpy engine calls the plain functions with component *arrays* of shape
  (N,) or (B, N): the functions are vectorised over agents and problems for free;
* the scalar numba kernel and the SIMD lane loops call ``numba.njit(inline="always")``
  versions of the same functions (made by the kernel modules when they are built),
  on scalars: the engines differ in memory layout and loop order, not in the physics.

Modules: :mod:`~shoal.models.fossen3` (the 3-DOF Fossen plant: M, C(nu), D(nu),
rotation), :mod:`~shoal.models.uncertainty` (Delta f of thesis 3.7 and its bound),
:mod:`~shoal.models.dsc` (the DSC law), :mod:`~shoal.models.consensus`
(consensus generators), :mod:`~shoal.models.faults` (fault-tolerant compensation),
:mod:`~shoal.models.link` (the acoustic network's link: delay, quantization, weight,
history interpolation, hold, loss, schedules), :mod:`~shoal.models.current` (the plant in a
current), :mod:`~shoal.models.navigation` and :mod:`~shoal.models.sensors` (EKF, sensors).

Table arithmetic, run once per run before the loop (numpy on whole arrays, not inlined into
kernels; the domain modules call it and the compiled engines call it on the blocks' kernel
records): :mod:`~shoal.models.fdi` (the computed FDI's threshold bounds and summary),
:mod:`~shoal.models.draws` (the seeded draws of the current, the sensors and the network),
:mod:`~shoal.models.link_tables` (the network's link tables and statistics).
"""

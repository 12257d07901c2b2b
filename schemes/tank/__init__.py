"""What the particle schemes of a tank share (wcsph, and sph_ale, which runs the wcsph cases): the set-up of a
fluid with Adami walls (:mod:`.setup`), the constants, equation of state and pair terms (:mod:`.physics`), the
element-wise kernels (:mod:`.elementwise`), the wall state (:mod:`.walls`), delta+ shifting (:mod:`.shifting`) and
:class:`~.solver.TankSolver`. Not a scheme: it registers nothing."""

"""The device conjugate-gradient iterations of the row-sum and first-moment solves (:mod:`.rowsum`): every
matrix-vector product a gather pass (the caller's), every dot product a device reduction in float64, no host
synchronisation inside the iterations. The element-wise kernels run as recorded launches on the solver's own arrays
(allocated once and never replaced: the recorded arguments stay valid) on the CPU, which costs a third of a plain
launch on the host — what bounds a CG iteration on small sets; on CUDA they are plain launches (a scheme's step
graph records those)."""

import warp as wp


class DeviceCG:
    """The CG half of :class:`~warp_sph.ops.rowsum.RowSumSolver` (it provides device, n, partials, scalars and the
    kernels of :func:`~warp_sph.ops.rowsum_kernels.cg_kernels`)."""

    _commands: dict
    _record: bool  # recorded launches: on the CPU only

    def _launch(self, kernel, dim: int, inputs: list, record: bool = True) -> None:
        """wp.launch of an element-wise CG kernel; record: as a recorded command reused on every later call with the
        same arrays (kept referenced with it, so their ids cannot be reused while it lives)."""
        if not (record and self._record):  # CUDA: plain launches (graph capture records them)
            wp.launch(kernel, dim=dim, inputs=inputs, device=self.device)
            return
        key = (kernel.key, dim) + tuple(id(a) if isinstance(a, wp.array) else a for a in inputs)
        hit = self._commands.get(key)
        if hit is None:
            hit = self._commands[key] = (wp.launch(kernel, dim=dim, inputs=inputs, device=self.device,
                                                   record_cmd=True), inputs)
        hit[0].launch()

    def _dot(self, a, b, slot: int, count=None, partials=None, scalars=None, record: bool = True) -> None:
        count = self.n if count is None else count
        partials = self.partials if partials is None else partials
        scalars = self.scalars if scalars is None else scalars
        nb = partials.shape[0]
        self._launch(self.dot_partial, nb, [a, b, count, partials], record)
        self._launch(self.dot_finish, 1, [partials, nb, scalars, slot], record)

    def _cg(self, iterations: int, matvec, count, partials, scalars, p, Mp, diag, x, r, z, record: bool = True):
        """k Jacobi-preconditioned CG iterations (device work only): matvec() writes Mp = M p. record=False for
        arrays that live for one solve only (the adjoint's)."""
        for _ in range(int(iterations)):
            matvec()
            self._dot(p, Mp, 1, count, partials, scalars, record)
            self._launch(self.advance_k, count, [scalars, p, Mp, diag, x, r, z], record)
            self._dot(r, z, 2, count, partials, scalars, record)
            self._launch(self.direction_k, count, [scalars, z, p], record)
            self._launch(self.shift_k, 1, [scalars], record)

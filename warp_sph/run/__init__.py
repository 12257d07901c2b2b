"""Floor 4: running a scheme — the Solver protocol, integrators, the device clock, the declared pass pipeline,
the run loop, parameters, the scheme and case contracts, :func:`simulate` and differentiable runs."""

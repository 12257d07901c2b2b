"""The shallow-water scheme's operator and option rules: what a run is refused for, before anything is built."""

from warp_sph.plugin import InputError, check_choice, check_support, get_kernel, operator_info, require_flux_pair

from .fluxes import FLUX_FUNCTIONS, FORMS, LIMITERS, RECONSTRUCTED


def check_operators(ops: dict, params: dict) -> None:
    check_support(float(params["h_factor"]), 1.0, get_kernel(params["kernel"]).support, "every particle")
    require_flux_pair(ops["flux"], "shallow-water", "mass",
                      "'conservative', 'renormalised_conservative' or 'lacome'")
    rec = operator_info(ops["reconstruction"])
    if rec.needs_grad_h:
        raise InputError(f"reconstruction operator {rec.name!r} needs grad h; use 'renormalised' or 'classic'")
    if params["form"] == "auto" and params["lagrangian"]:
        params["form"] = "wb_x"
    if params["flux_function"] == "hll" and params["form"] == "wb_x":
        raise InputError("flux_function='hll' with form='wb_x': the HLL flux-difference term does not vanish at "
                         "rest in the H/X form, which would break the exact lake at rest; use form='hydrostatic' "
                         "for HLL, or the Rusanov flux with wb_x")
    if params["form"] == "hydrostatic" and params["lagrangian"]:
        raise InputError("form='hydrostatic' is written for fixed (Eulerian) particles; use form='wb_x' with "
                         "lagrangian=True")
    check_choice("form", params["form"], ("auto",) + tuple(FORMS))
    check_choice("flux_function", params["flux_function"], tuple(FLUX_FUNCTIONS))
    check_choice("order", params["order"], (1, 2))
    check_choice("limiter", params["limiter"], ("auto",) + tuple(LIMITERS))
    check_choice("reconstruct", params["reconstruct"], ("auto",) + tuple(RECONSTRUCTED))

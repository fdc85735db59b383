"""Map a fitted Okamura-type structure onto the model's :class:`~pcnl_rig.model.params.ModelParams`.

The model's pre-puncture contact is a tip spring in series with the surface spring (quasi-statically a linear
spring), so the fitted curve ``a1·x + a2·x²`` is represented by its secant to the puncture point: the series stiffness
``f_p / x_p``.  That keeps the puncture force *and* the puncture depth; the curvature is lost (the report shows it).
Both springs are scaled by one factor, which keeps the base set's split between indentation and surface displacement.
After puncture the mapping is one to one: cutting force, Coulomb and viscous friction per unit length (N/mm → N/m,
N·s/mm² → N·s/m²).  The static friction limits D_p, D_n are scaled with their Coulomb values.
The fitted set has one tissue layer, thick enough for the deepest fitted run.
"""

from __future__ import annotations

import math

from pcnl_rig.analysis.okamura import OkamuraParams
from pcnl_rig.model.params import LayerParams, ModelParams, TissueParams


def _series(k1: float, k2: float) -> float:
    return k1 * k2 / (k1 + k2)


def to_model_params(fit: OkamuraParams, base: ModelParams, *, max_depth_mm: float, name: str = "fitted",
                    notes: list[str] | None = None) -> ModelParams:
    """A parameter set equal to ``base`` except its tissue, which carries the fitted values.

    :param max_depth_mm: deepest tip travel in tissue among the fitted runs (the layer is made at least this thick).
    :param notes: receives a line for every value that had to be clamped to the model's allowed range.
    """
    out = notes if notes is not None else []
    layer = base.tissue.layers[0]
    xp = fit.puncture_depth_mm if math.isfinite(fit.puncture_depth_mm) else fit.puncture_travel_mm()
    puncture_force_n = fit.puncture_force_n
    if math.isfinite(xp) and xp <= 0:
        # The fit reads the puncture as at the contact (a drop inside the sensor's noise): the runs say nothing of a
        # loading curve before it.  A threshold with the pre-puncture slope would leave a model that never punctures
        # (no cutting, no shaft friction): the model punctures on contact, on the base set's stiffness.
        out.append(f"the fit puts the puncture at the contact ({xp:.3g} mm): the model punctures on contact, with "
                   "the base set's stiffness")
        k_eff, puncture_force_n = _series(layer.contact_stiffness, layer.stiffness), 0.0
    elif math.isfinite(xp):
        k_eff = 1000.0 * fit.puncture_force_n / xp
    else:
        k_eff = 1000.0 * fit.a1_n_per_mm
    if not k_eff > 0:
        out.append(f"fitted stiffness {k_eff:.3g} N/m is not positive; kept the base set's")
        k_eff = _series(layer.contact_stiffness, layer.stiffness)
    scale = k_eff / _series(layer.contact_stiffness, layer.stiffness)

    def nonneg(value: float, what: str) -> float:
        if value < 0:
            out.append(f"fitted {what} {value:.4g} is negative; clamped to 0 for the model")
            return 0.0
        return value

    cp = nonneg(fit.friction_n_per_mm, "insertion friction") * 1000.0
    cn = nonneg(fit.retract_friction_n_per_mm, "retraction friction") * 1000.0
    dp = layer.friction_static_pos_n_m * (cp / layer.friction_coulomb_pos_n_m) if layer.friction_coulomb_pos_n_m \
        else cp
    dn = layer.friction_static_neg_n_m * (cn / layer.friction_coulomb_neg_n_m) if layer.friction_coulomb_neg_n_m \
        else cn
    thickness_m = max(layer.thickness_m, 1.1 * max_depth_mm / 1000.0)
    new_layer = LayerParams.model_validate({
        **layer.model_dump(),
        "name": "fitted",
        "thickness_m": min(thickness_m, 1.0),
        "stiffness": layer.stiffness * scale,
        "contact_stiffness": layer.contact_stiffness * scale,
        "puncture_force_n": max(puncture_force_n, 1e-3),
        "cutting_force_n": nonneg(fit.cutting_force_n, "cutting force"),
        "friction_coulomb_pos_n_m": cp,
        "friction_coulomb_neg_n_m": cn,
        "friction_static_pos_n_m": dp,
        "friction_static_neg_n_m": dn,
        "friction_viscous_pos_n_s_m2": nonneg(fit.damping_n_s_per_mm2, "insertion friction damping") * 1e6,
        "friction_viscous_neg_n_s_m2": nonneg(fit.retract_damping_n_s_per_mm2, "retraction friction damping") * 1e6,
    })
    return base.model_copy(update={"name": name, "tissue": TissueParams(layers=[new_layer])})


def from_model_params(params: ModelParams) -> OkamuraParams:
    """The Okamura-type structure a model set implies for its first layer (linear stiffness, a2 = 0)."""
    layer = params.tissue.layers[0]
    k = _series(layer.contact_stiffness, layer.stiffness) / 1000.0
    return OkamuraParams(
        a1_n_per_mm=k, a2_n_per_mm2=0.0, puncture_force_n=layer.puncture_force_n,
        cutting_force_n=layer.cutting_force_n, friction_n_per_mm=layer.friction_coulomb_pos_n_m / 1000.0,
        damping_n_s_per_mm2=layer.friction_viscous_pos_n_s_m2 / 1e6,
        retract_friction_n_per_mm=layer.friction_coulomb_neg_n_m / 1000.0,
        retract_damping_n_s_per_mm2=layer.friction_viscous_neg_n_s_m2 / 1e6,
        puncture_depth_mm=layer.puncture_force_n / k if k > 0 else float("nan"),
    )

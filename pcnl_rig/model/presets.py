"""Named parameter sets: ``thesis`` (the thesis' values), ``gel10`` (10 % ballistic gel on the rig), ``kidney``.

Sources and departures are given next to each value and collected in docs/model.md.
"""

from __future__ import annotations

import os
from pathlib import Path

from pcnl_rig.errors import ConfigError
from pcnl_rig.model.params import (
    ControllerParams,
    DeflectionParams,
    GridParams,
    LayerParams,
    ModelParams,
    NeedleParams,
    TargetParams,
    TissueParams,
)
from pcnl_rig.model.tomlio import load_params

#: Names accepted by :func:`preset`.
PRESETS: tuple[str, ...] = ("thesis", "gel10", "kidney")


def _thesis() -> ModelParams:
    # Needle: thesis material values (density 2800, E 7.0e10, elastic damping factor 2.58e-5 s) with the
    # "1 mm radius × 20 cm" geometry; the 5 mm × 30 cm variant is far too stiff to deflect by the reported mm.
    needle = NeedleParams(n_segments=5, length_m=0.20, outer_diameter_m=2.0e-3, inner_diameter_m=0.0,
                          youngs_modulus_pa=7.0e10, density_kg_m3=2800.0, alpha_s=2.58e-5, tip_radius_m=1.0e-3)
    # Tissue: the thesis' 5 cm block as 5 layers of 1 cm.  The contact and surface values are calibrated to its
    # Table 4.1 (the stated E = 63 kPa cannot give 1.4 N at a fraction of a millimetre through a 1 mm sphere:
    # Hertz gives ~0.07 N), see docs/model.md.
    layer = LayerParams(
        name="tissue", thickness_m=0.01,
        stiffness=6000.0, damping=200.0,          # surface: 0.2–0.3 mm at 1.4 N, slow (τ ≈ 23 ms) → small at speed
        contact_stiffness=2100.0, contact_damping=9.6,  # damping force / velocity in Table 4.1 ≈ 8.6–10.7 N·s/m
        puncture_force_n=1.4,                     # normal force at low speed (1.4 N); travel ≈ 0.7 mm as in Table 4.1
        contact_friction_static=0.007, contact_friction_kinetic=3.0e-5, stribeck_velocity_m_s=0.03,
        cutting_force_n=0.94,                     # Okamura et al. 2004 (bovine liver, 18 G)
        friction_static_pos_n_m=18.45, friction_static_neg_n_m=18.23,
        friction_coulomb_pos_n_m=10.57, friction_coulomb_neg_n_m=11.96,
        friction_viscous_pos_n_s_m2=212.31, friction_viscous_neg_n_s_m2=239.08,
        friction_delta_v_m_s=1.0e-4, shear_stiffness_n_m2=2.0e5, relaxation_time_s=0.0,
    )
    tissue = TissueParams(layers=[layer.model_copy(update={"name": f"layer{i}"}) for i in range(5)])
    return ModelParams(
        name="thesis", needle=needle, tissue=tissue,
        deflection=DeflectionParams(),
        grid=GridParams(enabled=False, radius_m=1.1e-3, contact_stiffness=1.0e7, contact_damping=100.0),
        target=TargetParams(),
        controller=ControllerParams(),
    )


def _gel10() -> ModelParams:
    """10 % ballistic gel (water:gelatin 9:1) and the rig's 20 cm 18 G stainless needle."""
    # 18 G: OD 1.270 mm, ID 0.838 mm (gauge tables); stainless steel E 200 GPa, 7900 kg/m³.
    needle = NeedleParams(n_segments=10, length_m=0.20, outer_diameter_m=1.270e-3, inner_diameter_m=0.838e-3,
                          youngs_modulus_pa=2.0e11, density_kg_m3=7900.0, alpha_s=1.0e-4, tip_radius_m=0.635e-3)
    layer = LayerParams(
        name="gel10", thickness_m=0.15,
        # The thesis saw about 1 mm of surface deformation at the entry point at 20 mm/s: with a puncture force of
        # 1.5 N that is a surface stiffness of ~1.5 N/mm and a softer tip contact (indentation ~0.6 mm).
        stiffness=1500.0, damping=15.0,
        contact_stiffness=2500.0, contact_damping=5.0,
        puncture_force_n=1.5,
        contact_friction_static=0.05, contact_friction_kinetic=0.02, stribeck_velocity_m_s=0.01,
        # Cutting and friction sized to the thesis' rig observation: forces inside ±5 N during the whole advance to
        # 15 cm at 20 mm/s: 0.5 N + (15 + 300·0.02) N/m · 0.15 m ≈ 3.7 N.
        cutting_force_n=0.5,
        friction_static_pos_n_m=20.0, friction_static_neg_n_m=20.0,
        friction_coulomb_pos_n_m=15.0, friction_coulomb_neg_n_m=15.0,
        friction_viscous_pos_n_s_m2=300.0, friction_viscous_neg_n_s_m2=300.0,
        friction_delta_v_m_s=2.0e-4, shear_stiffness_n_m2=5.0e4,
        relaxation_time_s=20.0,                   # gelatin is viscoelastic: held friction relaxes during a dwell
    )
    return ModelParams(
        name="gel10", needle=needle, tissue=TissueParams(layers=[layer]),
        deflection=DeflectionParams(enabled=False, natural_length_m=0.0),
        grid=GridParams(enabled=False, radius_m=0.8e-3),
        target=TargetParams(depth_m=0.10),
        controller=ControllerParams(),
    )


def _kidney() -> ModelParams:
    """The thesis set with the kidney motion observed under general anaesthesia (8 mm SI, 5 mm AP, 5 s period)."""
    base = _thesis()
    target = base.target.model_copy(update={"range_y_m": 0.008, "range_z_m": 0.005, "period_s": 5.0,
                                            "z_frequency_ratio": 1.0})
    return base.model_copy(update={"name": "kidney", "target": target})


def preset(name: str) -> ModelParams:
    """The named parameter set.

    :raises ConfigError: for an unknown name, listing the known ones.
    """
    builders = {"thesis": _thesis, "gel10": _gel10, "kidney": _kidney}
    try:
        return builders[name]()
    except KeyError:
        raise ConfigError(f"unknown model preset {name!r}; known presets: {', '.join(PRESETS)}") from None


def model_params(spec: str | Path | ModelParams) -> ModelParams:
    """A parameter set given by itself, by a preset name (``gel10``) or by a parameter file (``fitted.toml``): the
    one reading of every ``--model``, ``--preset``/``--params`` and ``--base``/``--base-preset`` pair.

    A :class:`~pathlib.Path`, a name ending in ``.toml``, a name with a folder in it, or an existing file is a file;
    any other name is a preset.

    :raises ConfigError: the preset is unknown (listing the known ones), or the file is missing or invalid.
    """
    if isinstance(spec, ModelParams):
        return spec
    if isinstance(spec, Path) or (spec not in PRESETS and _names_a_file(spec)):
        return load_params(spec)
    return preset(spec)


def _names_a_file(spec: str) -> bool:
    return spec.endswith(".toml") or "/" in spec or os.sep in spec or Path(spec).is_file()


def friction_scaled(params: ModelParams, factor: float) -> ModelParams:
    """``params`` with every layer's shaft friction (static and Coulomb, insertion side) scaled by ``factor``.

    Not a material: a way to make simulated gel resist enough to cross a force limit for real (safety tests and
    the stop-latency benchmark).
    """
    layers = [layer.model_copy(update={"friction_coulomb_pos_n_m": layer.friction_coulomb_pos_n_m * factor,
                                       "friction_static_pos_n_m": layer.friction_static_pos_n_m * factor})
              for layer in params.tissue.layers]
    return params.model_copy(update={"tissue": params.tissue.model_copy(update={"layers": layers})})


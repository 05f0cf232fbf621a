"""What the spec and the API fix, written out once by hand from their texts for the tests that
check the product against them (not derived from the code they check)."""

from __future__ import annotations

# spec section 18: the fixed report field names of each level
SPEC_FIELDS = {
    "tower": {
        "n_sides",
        "reference_radius_m",
        "side_length_m",
        "apothem_m",
        "cardinal_angle_deg",
        "cardinal_shift",
        "point_count",
    },
    "axis": {
        "bottom",
        "top",
        "direction",
        "hz_deg",
        "dv_deg",
        "dl_mm_per_m",
        "rms_m",
        "sections_rms_m",
        "sections_angle_deg",
    },
    "wall": {
        "eta",
        "label",
        "plane",
        "rms_m",
        "inliers",
        "rms_pcse_m",
        "dn_deg",
        "ds_deg",
        "dl_bot_m",
        "dl_top_m",
        "dl_bot_pct",
        "dl_top_pct",
        "dm_bot_m",
        "dm_top_m",
        "delta_bot_deg",
        "delta_top_deg",
        "dz_bot_left_m",
        "dz_bot_right_m",
        "dz_top_left_m",
        "dz_top_right_m",
    },
    "transition": {"t_mm"},
}


def default_artifacts(pset_name: str = "Pset_HBIMSymmetry") -> set[str]:
    """The files an analysis writes with the default export options (README, docs/api.md)."""
    return {
        "report.json",
        "model.ifc",
        f"{pset_name}.ids",
        "scene.usda",
        "scene.usdz",
        "viewer.html",
        "datasheet.html",
        "datasheet.pdf",
        "datasheet-pcse.svg",
        "datasheet-axis.svg",
        "datasheet-plan.svg",
        "datasheet-edges.svg",
    }


# the files of a comparison with both clouds (docs/comparisons.md)
COMPARISON_FILES = {
    "comparison.json",
    "comparison.csv",
    "comparison.html",
    "c2c.csv",
    "m3c2.csv",
    "changes.bcfzip",
    "comparison-fig15.svg",
    "comparison-fig16.svg",
    "comparison-fig17.svg",
}

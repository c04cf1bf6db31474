"""The ablation's variants, table and verdicts (on rows written here; the runs are the CLI's)."""

from __future__ import annotations

import pytest

from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.evaluation.ablation import (
    ablation_rows,
    ablation_variants,
    verdict,
    write_ablation,
)
from fmgrasp_env.transfer.params import STAGES
from fmgrasp_env.transfer.policies import FunctionalMapPolicy, make_policy


def test_variants_cover_every_switch_and_stage_once():
    names = ablation_variants()
    assert names[0] == "fm"
    stages = [n.split("-", 1)[1] for n in names[1:]]
    assert stages == [*FunctionalMapPolicy.switches, *STAGES]
    assert ablation_variants("cpd", ["surface_refine"]) == ["cpd", "cpd-surface_refine"]
    with pytest.raises(InvalidParameterError, match="unknown transfer stage 'orientation'"):
        ablation_variants("cpd", ["orientation"])  # an FM switch: CPD has no orientation term
    # Leaving stages out of the base leaves them out of every variant too.
    assert "fm-replan-replan" not in ablation_variants("fm-replan")


def test_fm_switches_become_match_options_in_order():
    p = make_policy("fm-orientation-table_heights-surface_refine", seed=0)
    assert p.match_options == {
        "upright": 0.0, "orientation": "none", "symmetry": "off", "extrinsic_start": "registered"
    }  # fmt: skip
    assert p.transfer.disable == ("surface_refine",)
    assert make_policy("fm-bijective").match_options["refine"] == "zoomout"
    assert make_policy("fm-orientation").match_options["orientation"] == "none"
    # The policy's table cue is a switch; the symmetry candidates are not ranked.
    reg = {"extrinsic_start": "registered"}
    assert make_policy("fm").match_options == {"upright": 5.0, "symmetry": "off", **reg}
    assert make_policy("fm-table_heights").match_options == {
        "upright": 0.0, "symmetry": "off", **reg
    }  # fmt: skip
    assert make_policy("fm-registered_start").match_options["extrinsic_start"] == "off"
    with pytest.raises(InvalidParameterError, match="symmetry_probe"):
        make_policy("fm-symmetry_probe")
    # A caller's options win over the policy's defaults.
    assert make_policy("fm", upright=2.0).match_options == {
        "upright": 2.0,
        "symmetry": "off",
        **reg,
    }
    assert make_policy("fm", symmetry="yaw").match_options == {
        "upright": 5.0, "symmetry": "yaw", **reg
    }  # fmt: skip


def _row(policy, tests, error):
    return dict(
        policy=policy, region_match_error=str(error),
        **dict(zip(("lift", "rotate", "shake", "part"), map(str, tests), strict=True)),
    )  # fmt: skip


def test_rows_count_changes_flips_and_errors(tmp_path):
    rows = {
        "test": [
            _row("fm", (1, 1, 1, 1), 0.004),
            _row("fm", (1, 1, 0, 1), 0.006),
            _row("fm-a", (1, 0, 0, 0), 0.050),
            _row("fm-a", (1, 1, 0, 1), 0.005),
            _row("fm-b", (1, 1, 1, 1), 0.004),
            _row("fm-b", (1, 1, 1, 1), 0.006),
        ],
        "validation": [
            _row("fm", (1, 1, 1, 1), 0.010),
            _row("fm-a", (1, 1, 1, 1), 0.030),
            _row("fm-b", (1, 1, 1, 1), ""),
        ],
    }
    recs = ablation_rows(rows, ["fm", "fm-a", "fm-b"])
    by = {(r["split"], r["variant"]): r for r in recs}
    assert by["test", "fm"]["shake"] == "50.00" and by["test", "fm"]["d_shake"] == "0"
    assert by["test", "fm-a"]["d_rotate"] == "-1" and by["test", "fm-a"]["d_part"] == "-1"
    assert by["test", "fm-a"]["flips"] == "1" and by["validation", "fm-a"]["flips"] == "1"
    assert by["test", "fm-b"]["d_shake"] == "1"
    assert by["test", "fm"]["median_region_error_mm"] == "5.0"
    assert by["validation", "fm-b"]["measured"] == "0"
    assert verdict(recs, "fm-a") == "helps" and verdict(recs, "fm-b") == "hurts"
    csv_path, md_path = write_ablation(rows, ["fm", "fm-a", "fm-b"], tmp_path)
    text = md_path.read_text()
    assert "## test" in text and "## validation" in text
    assert "| a | -3 | 2 | helps |" in text and "| b | +1 | 0 | hurts |" in text
    assert csv_path.read_text().splitlines()[0].startswith("split,variant,trials,lift")


def test_a_neutral_stage_that_prevents_flips_helps():
    rows = {"test": [_row("fm", (1, 1, 1, 1), 0.005), _row("fm-c", (1, 1, 1, 1), 0.040)]}
    recs = ablation_rows(rows, ["fm", "fm-c"])
    assert verdict(recs, "fm-c") == "helps"
    rows = {"test": [_row("fm", (1, 1, 1, 1), 0.005), _row("fm-c", (1, 1, 1, 1), 0.006)]}
    assert verdict(ablation_rows(rows, ["fm", "fm-c"]), "fm-c") == "neutral"

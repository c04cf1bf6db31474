"""The evaluation splits: which families at which seeds, the same from Python and the CLI."""

from __future__ import annotations

import pytest

from fmgrasp_env.assets import dataset
from fmgrasp_env.errors import InvalidParameterError
from fmgrasp_env.evaluation.runner import SPLITS, split_trial_specs, trial_specs


def test_dev_test_and_validation_are_disjoint_in_seeds_or_objects():
    dev = split_trial_specs("dev", ["fm"])
    test = split_trial_specs("test", ["fm"])
    val = split_trial_specs("validation", ["fm"])
    assert {s.object for s in dev} == {s.object for s in test} == set(dataset.FAMILIES)
    assert {s.seed for s in dev} == {0, 1, 2}
    assert {s.seed for s in test} == {1000, 1001, 1002}
    assert {s.object for s in val} == set(dataset.VALIDATION_FAMILIES)
    assert not set(dataset.VALIDATION_FAMILIES) & set(dataset.FAMILIES)
    # 4 families x 4 configurations x 3 seeds per policy, as Table I.
    assert len(dev) == len(test) == len(val) == 48


def test_a_split_is_trial_specs_with_its_families_and_first_seed():
    s = SPLITS["test"]
    expected = trial_specs(["fm", "oracle"], s.families, (1, 2), 2, base_seed=s.base_seed)
    assert split_trial_specs("test", ["fm", "oracle"], (1, 2), 2) == expected


def test_unknown_split_names_the_valid_ones():
    with pytest.raises(InvalidParameterError, match="dev, test, validation"):
        split_trial_specs("train", ["fm"])


def test_a_folder_of_one_source_or_sensor_refuses_trials_of_another(tmp_path):
    import json

    from fmgrasp_env.evaluation.runner import _check_same_settings

    (tmp_path / "run.json").write_text(
        json.dumps({"perception": "reconstruct", "source": "reconstruct", "earlier": []})
    )
    _check_same_settings(tmp_path, perception="reconstruct", source="reconstruct", sensor="ideal")
    with pytest.raises(InvalidParameterError, match="holds trials run with source 'reconstruct'"):
        _check_same_settings(tmp_path, perception="reconstruct", source="model", sensor="ideal")
    with pytest.raises(InvalidParameterError, match="sensor 'ideal'; this run asks for 'd435'"):
        _check_same_settings(
            tmp_path, perception="reconstruct", source="reconstruct", sensor="d435"
        )
    # A record from before the source setting existed holds exact-source trials.
    (tmp_path / "run.json").write_text(json.dumps({"perception": "reconstruct"}))
    with pytest.raises(InvalidParameterError, match="source 'model'"):
        _check_same_settings(
            tmp_path, perception="reconstruct", source="reconstruct", sensor="ideal"
        )

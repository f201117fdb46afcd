"""The formula artifacts' keys are pinned: they hold the support learners' defaults (``learner_defaults``), so a
change of how those options are declared must leave every key as it is (a changed key relearns every formula)."""

from __future__ import annotations

import pytest

from clsafe import book, config, pipeline
from clsafe.artifacts import config_hash


class _Captured(Exception):
    """Raised by the fake store instead of building: carries the artifact's kind and config."""

    def __init__(self, kind, config):
        super().__init__(kind)
        self.kind, self.config = kind, config


class _KeyOnlyStore:
    def get_or_build(self, kind, config, build, **_):
        raise _Captured(kind, config)


def _key(monkeypatch, fn, *args, **kwargs) -> str:
    """The hash of the config ``fn`` would store its artifact under (nothing is learned)."""
    monkeypatch.setattr(config, "store", lambda prof=None: _KeyOnlyStore())
    with pytest.raises(_Captured) as got:
        fn(*args, **kwargs)
    return f"{got.value.kind}:{config_hash(got.value.config)}"


def test_the_standard_formula_keys_are_pinned(monkeypatch):
    from clsafe.support import TRAJECTORY_SETTINGS

    prof = book.profile("standard")
    keys = {}
    for env in prof.envs:
        keys[env] = [
            _key(monkeypatch, pipeline.learn_formula_for, prof, env, 0, regime="uniform", progress=False),
            _key(monkeypatch, pipeline.learn_formula_for, prof, env, 0, regime="uniform", settings=TRAJECTORY_SETTINGS,
                 progress=False),
            _key(monkeypatch, pipeline.learn_whole_area, prof, env, 0, int(prof["support_S"]), regime="uniform",
                 progress=False),
        ]
    assert keys == PINNED_KEYS


def test_the_learners_defaults_in_the_keys_are_pinned():
    from clsafe.support import learn_support, learn_support_in_subareas, learn_supports_adaptive, validate

    formula = pipeline.learner_defaults(learn_support_in_subareas, learn_support)
    whole = pipeline.learner_defaults(learn_supports_adaptive, learn_support, validate)
    assert len([k for k in formula if k.startswith("learn_support.")]) == 32
    assert (config_hash(formula), config_hash(whole)) == PINNED_DEFAULTS


PINNED_KEYS = {
    "PointGoal1": ["formula:77ee9df5c7ecd14e", "formula:e0a74812e0a4f810", "whole_area:599563d5ee120db5"],
    "PointGoal2": ["formula:62901ba497e36ffa", "formula:35583de841b66ba2", "whole_area:d6e95d4772965585"],
    "PointGoal3": ["formula:5e36e67714fb449b", "formula:30cca7c2384acdcd", "whole_area:c28a134ed30cb002"],
}
PINNED_DEFAULTS = ("ef05c57d570a4827", "a1c647ae4302da5d")


def test_settings_may_name_either_options_dataclass_and_nothing_else():
    """A formula's settings are SubareaOptions or SupportOptions fields (the cost events' settings name both);
    any other name fails naming it, before anything is learned."""
    from clsafe.pipeline import formulas
    from clsafe.support import NEGATIVE_SETTINGS, SubareaOptions, SupportOptions

    prof = book.profile("standard")
    assert set(NEGATIVE_SETTINGS) & set(SubareaOptions.names()) and set(NEGATIVE_SETTINGS) & set(SupportOptions.names())
    cfg = formulas.formula_config(prof, "PointGoal1", 0, settings=NEGATIVE_SETTINGS)
    assert cfg["settings"] == dict(NEGATIVE_SETTINGS)
    with pytest.raises(ValueError, match=r"\['event_margins'\]"):
        formulas.formula_config(prof, "PointGoal1", 0, settings={"event_margins": 0.25})

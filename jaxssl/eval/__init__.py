"""Metrics, confidence intervals, experiment specs, the runner and the paper's plots.

``metrics``: hit rates (per step and cumulative), wrong visits per block,
travel, random-guess expectation, tidy summaries. ``stats``: normal and
(hierarchical) bootstrap intervals. ``spec``: experiment TOML specs.
``runner``: ``run_experiment``. ``plots``: figures and the headline table.
"""

from jaxssl.eval.metrics import (
    STEP_METRICS,
    cumulative_hit_rate,
    hit_rate,
    hits_within,
    per_ordering_metrics,
    random_expectation,
    summarize,
    travel_per_sample,
    wrong_visits_per_block,
)
from jaxssl.eval.spec import (
    ArmSpec,
    ExperimentSpec,
    SpecError,
    load_spec,
    select_arms,
    spec_from_dict,
)
from jaxssl.eval.stats import (
    Interval,
    bootstrap_ci,
    hierarchical_bootstrap_ci,
    normal_ci,
    z_value,
)

__all__ = [
    "STEP_METRICS", "cumulative_hit_rate", "hit_rate", "hits_within", "per_ordering_metrics",
    "random_expectation", "summarize", "travel_per_sample", "wrong_visits_per_block",
    "ArmSpec", "ExperimentSpec", "SpecError", "load_spec", "select_arms", "spec_from_dict",
    "Interval", "bootstrap_ci", "hierarchical_bootstrap_ci", "normal_ci", "z_value",
    "run_experiment",
]


def run_experiment(*args, **kwargs):
    """See :func:`jaxssl.eval.runner.run_experiment` (imported lazily: it pulls every stage)."""
    from jaxssl.eval.runner import run_experiment as _run

    return _run(*args, **kwargs)

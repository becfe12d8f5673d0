"""The self-supervised exploration episode (``lax.scan``) and the detector model.

``episode`` runs one sample ordering; ``run_episodes`` vmaps it over
orderings (and stacked layouts) and jits it once per learner.
"""

from jaxssl.explore.episode import (
    Detector,
    EpisodeTrace,
    episode,
    run_episodes,
    state_bytes,
    validate_episode_inputs,
)

__all__ = ["Detector", "EpisodeTrace", "episode", "run_episodes", "validate_episode_inputs",
           "state_bytes"]

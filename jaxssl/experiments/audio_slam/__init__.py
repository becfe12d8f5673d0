"""Speaker-following bearing-only SLAM with virtual landmarks (``jaxssl run evals/audio_slam.toml``).

GCC-PHAT bearings of a ReSpeaker-like array rendered per pose; a robot that
follows the speaker, drops a virtual landmark 2 m ahead at each stop and sees
the landmarks by bearing; dead reckoning with IMU-like drift, EKF-SLAM and an
ellipsoidal set-membership filter, each a pure JAX kernel vmapped over runs.

References: Lahemer & Rad, "An audio-based SLAM for indoor environments: a
robotic mixed reality presentation", Sensors 24, 2024 (§3.3, §4.2, Table 4).
"""

from jaxssl.experiments.audio_slam.bearings import (
    ArrayConfig,
    BearingPool,
    array_bearing,
    render_bearing_pool,
)
from jaxssl.experiments.audio_slam.ekf import (
    EkfState,
    bearing_model,
    ekf_bearing,
    ekf_drive,
    ekf_init,
    ekf_place,
    ekf_turn,
    wrap,
)
from jaxssl.experiments.audio_slam.ellipsoid import (
    EllipsoidState,
    contains,
    ell_bearing,
    ell_drive,
    ell_init,
    ell_place,
    ell_turn,
    outer_sum,
    strip_update,
)
from jaxssl.experiments.audio_slam.follow import FollowConfig, FollowRun, follow_run
from jaxssl.experiments.audio_slam.run import load_spec, main, run_metrics

__all__ = [
    "main", "load_spec", "run_metrics",
    "ArrayConfig", "BearingPool", "array_bearing", "render_bearing_pool",
    "EkfState", "wrap", "ekf_init", "ekf_turn", "ekf_drive", "ekf_place", "bearing_model",
    "ekf_bearing",
    "EllipsoidState", "outer_sum", "strip_update", "ell_init", "ell_turn", "ell_drive",
    "ell_place", "ell_bearing", "contains",
    "FollowConfig", "FollowRun", "follow_run",
]

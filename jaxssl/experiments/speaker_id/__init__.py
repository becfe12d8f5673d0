"""Active-speaker identification on real voices (``jaxssl run evals/speaker_id.toml``).

MFCC / GFCC (with deltas) frame features with gain normalisation and CMN;
per-speaker GMMs fitted by EM in JAX (full, diag, tied, spherical), a linear
SVM (C = 1) on GLDS sequence vectors, a frame DNN and a TDNN (flax + optax);
k-fold cross-validation by utterance; the follow gate.

References: Lahemer & Rad, "An audio-based SLAM for indoor environments: a
robotic mixed reality presentation", Sensors 24, 2024 (§3.4, Tables 1-2).
"""

from jaxssl.experiments.speaker_id.corpus import (
    Corpus,
    fold_ids,
    load_corpus,
    read_wav,
    upstream_test_mask,
)
from jaxssl.experiments.speaker_id.features import (
    FEATURE_SETS,
    FeatureConfig,
    corpus_features,
    frame_features,
)
from jaxssl.experiments.speaker_id.gmm import (
    COVARIANCE_TYPES,
    GmmParams,
    gmm_em,
    gmm_fit,
    gmm_init,
    gmm_log_prob,
    gmm_m_step,
)
from jaxssl.experiments.speaker_id.models import MODELS, ModelConfig, glds_expansion, score_model
from jaxssl.experiments.speaker_id.nets import Dnn, NetConfig, Tdnn, predict_net, train_net
from jaxssl.experiments.speaker_id.run import fold_interval, gate_rates, main
from jaxssl.experiments.speaker_id.spec import load_spec, parse_task

__all__ = [
    "main", "Corpus", "read_wav", "load_corpus", "fold_ids", "upstream_test_mask",
    "FEATURE_SETS", "FeatureConfig", "frame_features", "corpus_features",
    "COVARIANCE_TYPES", "GmmParams", "gmm_log_prob", "gmm_m_step", "gmm_em", "gmm_init",
    "gmm_fit", "MODELS", "ModelConfig", "glds_expansion", "score_model",
    "NetConfig", "Dnn", "Tdnn", "train_net", "predict_net",
    "fold_interval", "gate_rates", "load_spec", "parse_task",
]

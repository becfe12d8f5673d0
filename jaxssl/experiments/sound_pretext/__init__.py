"""Sound as pretext: learn to localize a quadrotor in camera frames, using its own noise.

A simulation of the study of Nava et al. ("Learning Visual Localization of a
Quadrotor Using Its Noise as Self-Supervision", IEEE RA-L 7(2), 2022): a
ground robot's pan-tilt camera (128 x 80 px) films a quadrotor in a textured
shoebox lab while a coincident XY pair of cardioids on the camera hears it. A
MobileNet-V2-like CNN learns the quadrotor's image position and distance from
few labelled frames, helped by predicting the stereo audio features of every
frame (the pretext task). ``jaxssl run evals/sound_pretext.toml`` runs every
arm of the paper's Fig. 6 over several seeds.

Modules: :mod:`.camera` (pinhole camera, ray-cast lab, quadrotor sprite),
:mod:`.flight` (trajectories, rotor speeds), :mod:`.audio` (rotor noise, shoebox
image sources with cardioid capsules, room and ego-noise), :mod:`.features`
(the 9, 3 and 192 audio features), :mod:`.dataset` (sessions and splits),
:mod:`.models` (flax networks), :mod:`.train` (arms, vmapped seeds),
:mod:`.metrics`, :mod:`.figures`, :mod:`.spec`, :mod:`.run` (``main``).
"""

from jaxssl.experiments.sound_pretext.features import band_features, mel_features, mono_features
from jaxssl.experiments.sound_pretext.run import main

__all__ = ["main", "band_features", "mono_features", "mel_features"]

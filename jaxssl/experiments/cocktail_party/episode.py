"""One batch of cocktail-party episodes: hear, localize, pick the target, drive, measure.

Per episode (all arms share the scene and the first recording):

1. the robot records ``recording_s`` at its start pose: the TV alone during the opening seconds,
   then the talkers (the target's first word is the keyword);
2. SEVD-MUSIC and GSVD-MUSIC (noise covariance from the TV-only opening) give up to
   ``max_sources`` active directions each;
3. the arms choose a direction: a random or the highest peak (MUSIC arms), or the
   speaker-ID + face pipeline (``id_*`` arms: the target is the registered user, or the
   keyword's voiceprint on mic 0 names them; delay-and-sum beams toward the candidates are
   scored by the target's GMM, the robot turns to the best one and verifies the face, else
   the next);
4. it turns there and locks onto the person its camera sees nearest that direction (none:
   it drives ``blind_travel_m`` toward it), then drives to ``stop_distance_m`` of them,
   straight or with the motion module (SEVD DoAs re-measured every ``replan_m``);
5. at the final pose a new recording is beamformed toward the true target and scored by
   SI-SDR against the dry target speech.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from jaxssl import signal as jsig
from jaxssl.experiments.cocktail_party import motion, music, render, scene, voice

__all__ = ["ARMS", "Setup", "run_batch", "analyse"]

#: The arms (Table 4 rows without SELDnet, plus Table 6's straight-vs-motion pair).
ARMS = ("sevd_random", "sevd_high", "gsvd_random", "gsvd_high", "id_straight", "id_motion")
_S_START, _S_VISION, _S_FINAL, _S_PICK = 1, 2, 100, 3
_STAGE = 10


class Setup:
    """Everything fixed across episodes: geometry, renderer, steering, GMMs, signal pools."""

    def __init__(self, spec, gmms, words, keywords, tv_clips):
        self.spec = spec
        d, a, so = spec.doa, spec.array, spec.sources
        self.fs = voice.FS
        self.size = np.asarray(spec.room["size"], float)
        self.mic_rel = scene.array_offsets(a["kind"])
        self.linear = a["kind"] == "ps_eye"
        step = np.deg2rad(d["grid_deg"])
        if self.linear:  # a line array hears its front and back alike: grid the front half
            self.grid = np.arange(-np.pi / 2, np.pi / 2 + 1e-9, step)
        else:
            self.grid = np.arange(0, 2 * np.pi - 1e-9, step)
        self.bins = music.band_bins(self.fs, d["nfft"], d["f_lo_hz"], d["f_hi_hz"])
        self.a = music.steering_table(self.mic_rel, self.grid, self.bins, fs=self.fs,
                                      nfft=d["nfft"])
        self.n_rec = int(round(d["recording_s"] * self.fs))
        self.n_lead = int(round(d["lead_in_s"] * self.fs))
        self.renderer = render.Renderer(spec.room["size"], spec.room["rt60_s"], fs=self.fs,
                                        n_taps=int(round(spec.room["rir_len_s"] * self.fs)),
                                        backend=spec.room["backend"],
                                        ism_order=spec.room["ism_order"], seed=spec.top["seed"])
        self.gmms, self.words, self.keywords, self.tv_clips = gmms, words, keywords, tv_clips
        self.gain_talk = render.spl_gain(so["talker_spl_db"], 1.0)
        self.gain_tv = render.spl_gain(so["tv_spl_db"], 1.5)
        self.noise_rms = 10 ** ((so["sensor_noise_spl_db"] - 94) / 20)
        m = spec.motion
        self.drive = motion.Drive(m["speed_mps"], m["dt_s"], m["turn_rate_rps"],
                                  m["wall_clearance_m"], m["person_clearance_m"])
        self.stage_steps = max(1, int(round(m["replan_m"] / (m["speed_mps"] * m["dt_s"]))))
        self.fov = np.deg2rad(spec.vision["fov_deg"])

    # -------------------------------------------------------------- recordings
    def mic_world(self, pose):
        """``[M, 3]`` mic positions of the array at ``pose (x, y, heading)``."""
        c, s = np.cos(pose[2]), np.sin(pose[2])
        rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        return self.mic_rel @ rot.T + np.array([pose[0], pose[1],
                                                self.spec.array["height_m"]])

    def sources_xyz(self, ep):
        so = self.spec.sources
        t = np.c_[ep.talkers, np.full(len(ep.talkers), so["talker_height_m"])]
        return np.vstack([t, [ep.tv[0], ep.tv[1], self.spec.array["height_m"]]])

    def signals(self, ep, seed, episode, stream, lead_in: bool, keyword: bool):
        """Dry source signals ``[S, T]`` (talkers then TV) of one recording, scaled to SPL."""
        rng = scene.rng_of(seed, episode, stream)
        start = self.n_lead if lead_in else 0
        sig = []
        for i, spk in enumerate(ep.speakers):
            first = None
            if keyword and i == ep.target:
                first = self.keywords[spk][int(rng.integers(len(self.keywords[spk])))]
            sig.append(self.gain_talk * scene.talk_signal(rng, self.words[spk], self.n_rec,
                                                          start, first))
        sig.append(self.gain_tv * scene.tv_signal(rng, self.tv_clips, self.n_rec))
        return np.stack(sig).astype(np.float32)

    def record(self, eps, poses, sigs, tags, seed):
        """Mixtures ``[B, M, T]`` and source images ``[B, S, M, T]`` at ``poses [B, 3]``."""
        B = self.spec.top["batch"]
        n = len(poses)
        pad = lambda x: np.concatenate([x, np.repeat(x[:1], B - len(x), 0)])  # noqa: E731
        mics = np.stack([self.mic_world(p) for p in poses])
        srcs = np.stack([self.sources_xyz(e) for e in eps])
        # every batch is padded to B rows: one compiled program per shape, whatever n is
        rirs = self.renderer(pad(mics), pad(srcs), pad(np.asarray(tags)))
        imgs = np.asarray(_convolve_batch(jnp.asarray(rirs), jnp.asarray(pad(sigs))))[:n]
        rng = np.random.default_rng([seed, int(tags[0]) if n else 0, 7])
        mix = imgs.sum(axis=1) + self.noise_rms * rng.standard_normal(imgs.shape[:1]
                                                                       + imgs.shape[2:])
        return mix.astype(np.float32), imgs


_convolve_batch = jax.jit(jax.vmap(render.convolve))


@partial(jax.jit, static_argnames=("nfft", "hop", "n_lead_frames", "max_src", "t_r",
                                   "win_hop", "num_sub", "fs", "n_lead"))
def analyse(x, a, grid, bins, gmms, mic_rel, *, nfft, hop, n_lead_frames, max_src, t_r,
            win_hop, num_sub, threshold, fs, n_lead):
    """DoA and voice analysis of one recording ``x [M, T]`` (array frame).

    Returns a dict: ``sevd``/``gsvd`` spectra ``[n_az]`` and :class:`music.Sources`, the
    keyword's speaker scores from mic 0 ``[n_spk]``, and the beams' scores
    ``[max_src, n_spk]`` toward the SEVD sources.
    """
    X = jsig.stft(x, nperseg=nfft, noverlap=nfft - hop)[:, bins, :]
    talk, noise = X[..., n_lead_frames + 1:], X[..., 1:n_lead_frames - 1]
    s_sevd = music.sevd_music(talk, a, num_src=num_sub, t_r=t_r, hop=win_hop).mean(0)
    K = music.noise_covariance(noise)
    s_gsvd = music.gsvd_music(talk, K, a, num_src=num_sub, t_r=t_r, hop=win_hop).mean(0)
    src_s = music.active_sources(s_sevd, grid, max_src=max_src, threshold=threshold)
    src_g = music.active_sources(s_gsvd, grid, max_src=max_src, threshold=threshold)
    seg = x[:, n_lead:]
    kw = voice.speaker_scores(gmms, *voice.features(seg[0]))
    beams = jax.vmap(lambda az: render.delay_and_sum(seg, mic_rel, az, fs=fs))(src_s.azimuth)
    beam_scores = jax.vmap(lambda b: voice.speaker_scores(gmms, *voice.features(b)))(beams)
    return {"sevd": s_sevd, "gsvd": s_gsvd, "src_sevd": src_s, "src_gsvd": src_g,
            "kw_scores": kw, "beam_scores": beam_scores}


def _analyse_batch(setup: Setup, mix):
    d = setup.spec.doa
    n_sub = min(setup.spec.doa["max_sources"] + 1, setup.mic_rel.shape[0] - 1)
    f = jax.vmap(lambda x: analyse(
        x, setup.a, jnp.asarray(setup.grid), jnp.asarray(setup.bins), setup.gmms,
        jnp.asarray(setup.mic_rel), nfft=d["nfft"], hop=d["hop"],
        n_lead_frames=setup.n_lead // d["hop"], max_src=d["max_sources"], t_r=d["t_r"],
        win_hop=d["window_hop"], num_sub=n_sub, threshold=d["threshold"], fs=setup.fs,
        n_lead=setup.n_lead))
    B = setup.spec.top["batch"]
    n = len(mix)
    full = np.concatenate([mix, np.repeat(mix[:1], B - n, 0)]) if n < B else mix
    return jax.tree_util.tree_map(lambda v: np.asarray(v)[:n], f(jnp.asarray(full)))


def _world_candidates(setup, az_rel, heading):
    """World azimuths to look at for each array-frame DoA (a line array adds the mirror)."""
    out = [heading + az_rel]
    if setup.linear:
        out.append(heading + np.pi - az_rel)
    return out


def _look(setup, ep, pos, az):
    """Index of the talker the camera sees nearest ``az`` from ``pos`` (-1: nobody)."""
    vi = setup.spec.vision
    off = np.abs(scene.wrap(scene.bearing(ep.talkers, pos) - az))
    dist = np.linalg.norm(ep.talkers - pos, axis=-1)
    ok = (off <= setup.fov / 2) & (dist <= vi["max_range_m"])
    return int(np.argmin(np.where(ok, off, np.inf))) if ok.any() else -1


def _goal(setup, ep, pos, rel, heading, order):
    """(goal [2], stop distance, locked talker or -1) for the array-frame DoAs ``rel``
    tried in ``order`` from the pose ``(pos, heading)``."""
    for i in order:
        for az in _world_candidates(setup, rel[i], heading):
            p = _look(setup, ep, pos, az)
            if p >= 0:
                return ep.talkers[p], setup.spec.motion["stop_distance_m"], p
    az = heading + rel[order[0]]
    m = setup.spec.motion
    g = np.clip(pos + m["blind_travel_m"] * np.array([np.cos(az), np.sin(az)]),
                m["wall_clearance_m"], setup.size[:2] - m["wall_clearance_m"])
    return g, 0.05, -1


def _id_goal(setup, ep, pos, rel, heading, active, res, rng):
    """The ID + face pipeline's goal: voice-ranked candidates, face-verified.

    The target's identity is the registered user's (``voice.identity = 'registered'``) or
    the closed-set ID of the keyword heard on mic 0 (``'keyword'``)."""
    vi = setup.spec.vision
    kw_who = int(np.argmax(res["kw_scores"]))
    who = kw_who if setup.spec.voice["identity"] == "keyword" else int(ep.speakers[ep.target])
    bs = res["beam_scores"]
    rival = np.max(np.where(np.arange(bs.shape[1])[None] == who, -np.inf, bs), axis=1)
    score = np.where(active, bs[:, who] - rival, -np.inf)
    order = [int(i) for i in np.argsort(-score, kind="stable") if active[i]]
    seen = []
    for i in order:
        for az in _world_candidates(setup, rel[i], heading):
            p = _look(setup, ep, pos, az)
            if p < 0 or p in seen:
                continue
            seen.append(p)
            to_robot = scene.bearing(pos, ep.talkers[p])
            yaw = scene.wrap(ep.facing[p] - to_robot)
            dist = float(np.linalg.norm(ep.talkers[p] - pos))
            hit = motion.face_hit_probability(yaw, dist, p_max=vi["p_max"],
                                              max_yaw=np.deg2rad(vi["max_yaw_deg"]),
                                              full_range=vi["full_range_m"],
                                              max_range=vi["max_range_m"])
            is_target = ep.speakers[p] == who
            if rng.random() < (hit if is_target else vi["false_accept"]):
                return ep.talkers[p], setup.spec.motion["stop_distance_m"], p, kw_who
    if seen:  # nobody verified: follow the voice
        return ep.talkers[seen[0]], setup.spec.motion["stop_distance_m"], seen[0], kw_who
    g, s, p = _goal(setup, ep, pos, rel, heading, order)
    return g, s, p, kw_who


def _drive_batch(setup, poses, goals, stops, people, iaz, ion, zt, zi, w_i, n_steps):
    m = setup.spec.motion
    st = motion.DriveState(jnp.asarray(poses, jnp.float32), jnp.zeros(len(poses), bool),
                           jnp.zeros(len(poses), jnp.float32))
    f = jax.vmap(lambda s, g, sd, pp, a, o, t, z: motion.drive(
        s, g, sd, pp, a, o, t, z, m["w_target"], w_i, jnp.asarray(setup.size[:2], jnp.float32),
        n_steps=n_steps, params=setup.drive))
    out, trail = f(st, jnp.asarray(goals, jnp.float32), jnp.asarray(stops, jnp.float32),
                   jnp.asarray(people, jnp.float32), jnp.asarray(iaz, jnp.float32),
                   jnp.asarray(ion), jnp.asarray(zt, jnp.float32), jnp.asarray(zi, jnp.float32))
    return jax.tree_util.tree_map(np.asarray, out), np.asarray(trail)


def _match_target(setup, src, heading, pos, goal):
    """Per episode: interferer slots (the SEVD sources not toward the goal) and ζ̄'s."""
    t_az = scene.bearing(goal, pos)
    az = heading[:, None] + src.azimuth
    on = src.active.copy()
    vmax = np.max(np.where(on, src.value, 0.0), axis=1, keepdims=True)
    val = src.value / np.maximum(vmax, 1e-30)
    near = np.abs(scene.wrap(az - t_az[:, None])) < np.deg2rad(20.0)
    if setup.linear:  # the mirror of the target's peak is the target too
        mirror = heading[:, None] + np.pi - src.azimuth
        near |= np.abs(scene.wrap(mirror - t_az[:, None])) < np.deg2rad(20.0)
    zt = np.where((near & on).any(1), np.max(np.where(near & on, val, 0), 1), 1.0)
    return az, on & ~near, zt, val


def run_batch(setup: Setup, episodes: list[int], eps: list[scene.Episode]) -> dict:
    """Run ``eps`` (numbers ``episodes``) through every arm; per-episode result arrays."""
    spec, seed = setup.spec, setup.spec.top["seed"]
    n = len(eps)
    starts = np.stack([e.start for e in eps])
    sigs = np.stack([setup.signals(e, seed, k, _S_START, True, True)
                     for e, k in zip(eps, episodes, strict=True)])
    mix, _ = setup.record(eps, starts, sigs, [k * 1000 + _S_START for k in episodes], seed)
    res = _analyse_batch(setup, mix)
    out = {"doa": _doa_errors(setup, eps, starts, res)}
    goals = {a: [] for a in ARMS}
    rng_v = [scene.rng_of(seed, k, _S_VISION) for k in episodes]
    rng_p = [scene.rng_of(seed, k, _S_PICK) for k in episodes]
    who = np.zeros(n, int)
    for b, ep in enumerate(eps):
        pos, hd = starts[b, :2], starts[b, 2]
        for meth in ("sevd", "gsvd"):
            src = res[f"src_{meth}"]
            act = np.flatnonzero(src.active[b])
            pick = int(rng_p[b].choice(act))
            goals[f"{meth}_random"].append(_goal(setup, ep, pos, src.azimuth[b], hd, [pick]))
            goals[f"{meth}_high"].append(_goal(setup, ep, pos, src.azimuth[b], hd,
                                               [int(act[0])]))
        src = res["src_sevd"]
        g, s, p, who[b] = _id_goal(setup, ep, pos, src.azimuth[b], hd, src.active[b],
                                   {k: res[k][b] for k in ("kw_scores", "beam_scores")},
                                   rng_v[b])
        goals["id_straight"].append((g, s, p))
        goals["id_motion"].append((g, s, p))
    people = np.stack([np.vstack([e.talkers, e.tv[None]]) for e in eps])
    K = spec.doa["max_sources"]
    final, locked, paths, trails, reached = {}, {}, {}, {}, {}
    for arm in ARMS:
        G = np.stack([g[0] for g in goals[arm]])
        S = np.array([g[1] for g in goals[arm]])
        locked[arm] = np.array([g[2] for g in goals[arm]])
        poses = starts.copy()
        poses[:, 2] = scene.bearing(G, starts[:, :2])  # turn toward the chosen direction
        # the locked person is the goal, not an obstacle
        ppl = np.stack([np.where((np.arange(len(pp)) == lk)[:, None], 1e6, pp)
                        for pp, lk in zip(people, locked[arm], strict=True)])
        if arm != "id_motion":
            st, tr = _drive_batch(setup, poses, G, S, ppl, np.zeros((n, K)),
                                  np.zeros((n, K), bool), np.ones(n), np.zeros((n, K)), 0.0,
                                  spec.motion["max_steps"])
        else:
            st, tr = _motion_arm(setup, eps, episodes, poses, G, S, ppl, res, starts)
        final[arm], paths[arm], trails[arm], reached[arm] = st.pose, st.path, tr, st.done
    out.update(_final_scores(setup, eps, episodes, final))
    for arm in ARMS:
        tgt = np.stack([e.talkers[e.target] for e in eps])
        dist = np.linalg.norm(final[arm][:, :2] - tgt, axis=-1)
        face = np.abs(scene.wrap(scene.bearing(tgt, final[arm][:, :2]) - final[arm][:, 2]))
        ok = (dist <= spec.metrics["success_radius_m"]) & (face <= setup.fov / 2)
        out[arm] = {"success": ok.astype(float), "distance_m": dist,
                    "si_sdr_db": out.pop(f"sisdr_{arm}"), "locked": locked[arm],
                    "path_m": paths[arm], "final": final[arm], "trail": trails[arm],
                    "reached": np.asarray(reached[arm], bool)}
    out["who_correct"] = np.array([e.speakers[e.target] for e in eps]) == who
    return out


def _motion_arm(setup, eps, episodes, poses, G, S, ppl, res, starts):
    """The motion module: drive ``stage_steps``, re-measure SEVD DoAs, repeat."""
    spec, seed = setup.spec, setup.spec.top["seed"]
    n = len(eps)
    total = spec.motion["max_steps"]
    src = res["src_sevd"]
    iaz, ion, zt, zi = _match_target(setup, src, starts[:, 2], starts[:, :2], G)
    st = motion.DriveState(poses, np.zeros(n, bool), np.zeros(n))
    trails, k = [], 0
    while k < total:
        steps = min(setup.stage_steps, total - k)
        new, tr = _drive_batch(setup, st.pose, G, S, ppl, iaz, ion, zt, zi,
                               spec.motion["w_interferer"], steps)
        trails.append(tr)
        st = motion.DriveState(new.pose, new.done, st.path + new.path)
        k += steps
        todo = np.flatnonzero(~st.done)
        if k >= total or todo.size == 0:
            break
        stage = _STAGE + k // setup.stage_steps
        for lo in range(0, todo.size, spec.top["batch"]):
            idx = todo[lo:lo + spec.top["batch"]]
            sub = [eps[i] for i in idx]
            sigs = np.stack([setup.signals(eps[i], seed, episodes[i], stage, True, False)
                             for i in idx])
            mix, _ = setup.record(sub, st.pose[idx], sigs,
                                  [episodes[i] * 1000 + stage for i in idx], seed)
            r = _analyse_batch(setup, mix)["src_sevd"]
            a, o, t, z = _match_target(setup, r, st.pose[idx, 2], st.pose[idx, :2], G[idx])
            iaz[idx], ion[idx], zt[idx], zi[idx] = a, o, t, z
    trail = np.concatenate(trails, axis=1)
    if trail.shape[1] < total:
        trail = np.concatenate([trail, np.repeat(trail[:, -1:], total - trail.shape[1], 1)], 1)
    return st, trail


def _final_scores(setup, eps, episodes, final):
    """SI-SDR (dB) of a delay-and-sum beam toward the true target at each arm's final pose.

    All arms hear the same final recording (same words), so equal poses are rendered once."""
    seed = setup.spec.top["seed"]
    keys, uniq = {}, []
    for arm in ARMS:
        for b in range(len(eps)):
            key = (b,) + tuple(np.round(final[arm][b], 4))
            if key not in keys:
                keys[key] = len(uniq)
                uniq.append((b, final[arm][b]))
    scores = np.zeros(len(uniq))
    B = setup.spec.top["batch"]
    for lo in range(0, len(uniq), B):
        chunk = uniq[lo:lo + B]
        sub = [eps[b] for b, _ in chunk]
        poses = np.stack([p for _, p in chunk])
        sigs = np.stack([setup.signals(eps[b], seed, episodes[b], _S_FINAL, False, False)
                         for b, _ in chunk])
        mix, _ = setup.record(sub, poses, sigs, [episodes[b] * 1000 + _S_FINAL
                                                 for b, _ in chunk], seed)
        for j, (b, p) in enumerate(chunk):
            ep = eps[b]
            tgt = ep.talkers[ep.target]
            az = scene.bearing(tgt, p[:2]) - p[2]
            beam = render.delay_and_sum(jnp.asarray(mix[j]), jnp.asarray(setup.mic_rel),
                                        jnp.asarray(az, jnp.float32), fs=setup.fs)
            z = setup.spec.sources["talker_height_m"] - setup.spec.array["height_m"]
            d = float(np.sqrt(np.sum((tgt - p[:2]) ** 2) + z**2))
            delay = d / 343.0 + render.RIR_DELAY / setup.fs
            scores[lo + j] = float(render.si_sdr(beam, jnp.asarray(sigs[j, ep.target]),
                                                 delay, fs=setup.fs))
    out = {}
    for arm in ARMS:
        out[f"sisdr_{arm}"] = np.array([scores[keys[(b,) + tuple(np.round(final[arm][b], 4))]]
                                        for b in range(len(eps))])
    return out


def _doa_errors(setup, eps, starts, res):
    """Per talker and method: angular error (deg) to the nearest active peak ``[B, T]``,
    plus whether the TV got a peak (within 10°)."""
    out = {}
    for meth in ("sevd", "gsvd"):
        src = res[f"src_{meth}"]
        errs, tv = [], []
        for b, ep in enumerate(eps):
            az = np.concatenate(_world_candidates(setup, src.azimuth[b], starts[b, 2]))
            on = np.concatenate([src.active[b]] * (2 if setup.linear else 1))
            true = scene.bearing(np.vstack([ep.talkers, ep.tv[None]]), starts[b, :2])
            e = np.abs(scene.wrap(true[:, None] - az[None]))
            e = np.rad2deg(np.min(np.where(on[None], e, np.inf), axis=1))
            errs.append(e[:-1])
            tv.append(e[-1] <= 10.0)
        out[meth] = np.stack(errs)
        out[f"{meth}_tv"] = np.array(tv)
    return out

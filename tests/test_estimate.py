"""Tests of frfid.measure.estimate against scipy, the true plant and Monte-Carlo statistics."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

from frfid.errors import FrfidError
from frfid.measure.estimate import (
    MultisineInfo,
    SpectralSettings,
    cross_spectra,
    default_nperseg,
    estimate_frf,
    sensitivity_route,
)
from frfid.measure.excitation import ExcitationSpec
from frfid.measure.rig import controller_frf, sampled_true_frf, simulate_rig
from frfid.robots import load_robot

FS = 4000.0


def quiet(robot, **joint_changes):
    """The robot without friction, noise, quantisation and saturation unless re-enabled."""
    changes = dict(
        coulomb_nm=0.0, noise_std_rad=0.0, encoder_counts_per_rev=2**60, saturation_nm=1e9
    )
    changes.update(joint_changes)
    return dataclasses.replace(
        robot, joints=tuple(dataclasses.replace(j, **changes) for j in robot.joints)
    )


def estimate(exp, robot, **kw):
    return estimate_frf(
        exp.d,
        exp.u,
        exp.y,
        exp.fs_hz,
        controller_frf=controller_frf(robot, exp.fs_hz),
        multisine=exp.multisine_info(),
        excited=exp.excited,
        **kw,
    )


@pytest.mark.parametrize(
    "settings",
    [
        SpectralSettings(nperseg=512),
        SpectralSettings(nperseg=1000, overlap=0.25, window="hamming", detrend="constant"),
        SpectralSettings(nperseg=256, overlap=0.0, window="boxcar", detrend="none"),
    ],
)
def test_cross_spectra_equal_scipy_csd(settings):
    rng = np.random.default_rng(0)
    x = rng.standard_normal((2, 3, 6000)).cumsum(axis=-1)  # drifting, like joint angles
    freq, G, n_seg, _ = cross_spectra(x, 1000.0, settings)
    nper = settings.nperseg
    noverlap = nper - settings.step(nper)
    detrend = False if settings.detrend == "none" else settings.detrend
    for e in range(2):
        for a in range(3):
            for b in range(3):
                f_ref, g_ref = signal.csd(
                    x[e, b], x[e, a], 1000.0, settings.window, nper, noverlap, detrend=detrend
                )
                assert np.allclose(freq, f_ref)
                # equal to 1e-12 of the spectrum's peak (the tolerance)
                assert np.abs(G[e, a, b] - g_ref).max() <= 1e-12 * np.abs(g_ref).max()
    assert n_seg == (6000 - nper) // settings.step(nper) + 1


def test_settings_json_round_trip():
    st = SpectralSettings(window="hamming", nperseg=2048, overlap=0.25, detrend="constant")
    assert SpectralSettings.from_json(st.to_json()) == st
    with pytest.raises(FrfidError, match="unknown"):
        SpectralSettings.from_json({"segment": 3})


def test_default_nperseg():
    assert default_nperseg(400_000, 4000.0) == 16384  # 4.1 s segments, 47 averages
    assert default_nperseg(80_000, 4000.0) == 16384
    assert default_nperseg(40_000, 4000.0) == 8192  # keeps >= 8 segments
    assert default_nperseg(100, 4000.0) == 16
    with pytest.raises(FrfidError, match="record too short"):
        SpectralSettings(nperseg=4096).resolved_nperseg(1000, FS)


@pytest.mark.parametrize("name", ["slave", "master"])
def test_noise_estimate_matches_true_plant_within_its_std(name):
    """Linear part + quantisation + sensor noise + saturation (no friction, see below).

    With the errors circular Gaussian of std H_std, |H - H_true| / H_std is Rayleigh: its
    median is sqrt(ln 2) = 0.83 and P(> 5) = e^-25, so 5 sigma on every line is a hard
    bound and the median checks that H_std is neither too small nor too large.
    """
    robot = load_robot(name)
    rig = quiet(
        robot,
        noise_std_rad=robot.joints[0].noise_std_rad,
        encoder_counts_per_rev=robot.joints[0].encoder_counts_per_rev,
        saturation_nm=robot.joints[0].saturation_nm,
    )
    exp = simulate_rig(rig, ExcitationSpec(), FS, 16.0, seed=3)
    frf = estimate(exp, rig, band_hz=(0.1, 200.0))  # the excitation band
    truth = sampled_true_frf(rig, frf.freq_hz, FS)
    good = frf.coherence > 0.95
    assert good[np.eye(3, dtype=bool)].mean() > 0.8  # diagonal: coherent over most lines
    for H in (frf.H, frf.H_sens):
        z = np.abs(H - truth)[good] / frf.H_std[good]
        assert z.max() < 5.0
        assert 0.5 < np.median(z) < 1.2
    # route agreement: without saturation the law u = d - C y holds exactly in the data,
    # and then both routes are algebraically identical (push-through identity) up to the
    # window leakage of the controller's impulse response across segment edges (~1e-5)
    rel = np.abs(frf.H - frf.H_sens) / np.abs(frf.H)
    assert np.median(rel[good]) < 1e-4


def test_full_rig_with_friction_stays_near_the_linear_part():
    """With Coulomb friction the estimate is the best linear approximation of a nonlinear
    joint: friction adds an equivalent damping c_eq = F sqrt(2/pi) / sigma_v (Bussgang),
    which for the slave's joints (F = 0.01-0.05 N m, sigma_v ~ 0.4-0.5 rad/s) is 10-15 %
    of the viscous damping b. The gain below the mechanical pole may drop by that much;
    far above it inertia dominates and the estimate is within a few percent."""
    robot = load_robot("slave")
    exp = simulate_rig(robot, ExcitationSpec(), FS, 16.0, seed=1)
    frf = estimate(exp, robot)
    truth = sampled_true_frf(robot, frf.freq_hz, FS)
    f = frf.freq_hz
    for j in range(3):
        coherent = frf.coherence[j, j] > 0.95
        rel = np.abs(frf.H[j, j] - truth[j, j]) / np.abs(truth[j, j])
        assert np.all(rel[coherent & (f > 0.5) & (f < 150)] < 0.2)
        assert np.median(rel[coherent & (f > 20) & (f < 150)]) < 0.03
    rel_routes = np.abs(frf.H - frf.H_sens) / np.abs(frf.H)
    assert np.median(rel_routes[frf.coherence > 0.95]) < 0.01


def test_master_frf_shows_its_flexible_modes():
    robot = load_robot("master")
    exp = simulate_rig(robot, ExcitationSpec(), FS, 16.0, seed=2)
    frf = estimate(exp, robot)
    f = frf.freq_hz
    for j, joint in enumerate(robot.joints):
        # divide out the rigid part K/(s(tau s + 1)): what remains is the flexible mode
        s = 2j * np.pi * f
        flex = np.abs(frf.H[j, j] * s * (joint.tau_s * s + 1) / joint.gain)
        lo, hi = joint.flex.antiresonance_hz, joint.flex.resonance_hz
        win = (f > 0.6 * lo) & (f < 1.5 * hi)
        f_peak = f[win][np.argmax(flex[win])]
        f_dip = f[win][np.argmin(flex[win])]
        resolution = f[1] - f[0]
        assert abs(f_peak - hi) < 2 * resolution + 0.02 * hi
        assert abs(f_dip - lo) < 2 * resolution + 0.02 * lo
        assert flex[win].max() > 5 and flex[win].min() < 0.3  # a clear peak and notch


def test_route_disagreement_reveals_a_wrong_controller_and_saturation():
    robot = load_robot("slave")
    rig = quiet(robot)
    exp = simulate_rig(rig, ExcitationSpec(), FS, 8.0, seed=0)
    ctrl = controller_frf(rig, FS)
    wrong = estimate_frf(
        exp.d, exp.u, exp.y, FS, controller_frf=lambda f: 1.1 * ctrl(f), band_hz=(0.5, 200)
    )
    # route 1 with C 10 % too large: H_sens = (S^-1 - I)/(1.1 C) = H / 1.1, a relative
    # route difference of 1 - 1/1.1 = 9.1 % (up to the ~1e-5 leakage of the controller law)
    rel = np.abs(wrong.H - wrong.H_sens) / np.abs(wrong.H)
    assert np.median(rel) == pytest.approx(1 - 1 / 1.1, rel=1e-3)
    sat = quiet(robot, saturation_nm=1.0)  # d has RMS 2 N m on joint 1: heavy clipping
    exp_sat = simulate_rig(sat, ExcitationSpec(), FS, 8.0, seed=0)
    frf_sat = estimate(exp_sat, sat)
    band = (frf_sat.freq_hz > 0.5) & (frf_sat.freq_hz < 200)
    rel = np.abs(frf_sat.H[0, 0] - frf_sat.H_sens[0, 0]) / np.abs(frf_sat.H[0, 0])
    assert np.median(rel[band]) > 0.03


def test_multisine_lines_are_leakage_free():
    """Noise-free linear loop, whole periods in steady state: exact to rounding.

    The slowest closed-loop pole of the slave (near the lead zero, ~5.8 rad/s) decays by
    e^-35 over the 6 s of dropped transient, far below 1e-9.
    """
    robot = load_robot("slave")
    spec = ExcitationSpec(
        kind="multisine", band_hz=(1.0, 200.0), period_s=0.5, transient_periods=12
    )
    exp = simulate_rig(robot, spec, FS, 8.0, seed=0, imperfections=False)
    frf = estimate(exp, robot)
    assert np.allclose(frf.freq_hz, exp.lines_hz)
    truth = sampled_true_frf(robot, frf.freq_hz, FS)
    scale = np.abs(truth).max(axis=(0, 1))
    assert np.all(np.abs(frf.H - truth) < 1e-9 * scale)
    assert np.all(np.abs(frf.H_sens - truth) < 1e-9 * scale)
    assert np.all(frf.H_std < 1e-9 * scale)
    assert np.all(frf.coherence[np.eye(3, dtype=bool)] > 1 - 1e-12)


def test_multisine_std_from_period_scatter():
    """With sensor noise, H_std from the period scatter must explain the error (Rayleigh)."""
    robot = load_robot("master")
    rig = quiet(robot, noise_std_rad=2e-4)
    spec = ExcitationSpec(
        kind="multisine", band_hz=(1.0, 200.0), period_s=0.25, transient_periods=8
    )
    exp = simulate_rig(rig, spec, FS, 12.0, seed=5)
    frf = estimate(exp, rig)
    truth = sampled_true_frf(rig, frf.freq_hz, FS)
    z = np.abs(frf.H - truth) / frf.H_std
    assert z.max() < 5.0
    assert 0.6 < np.median(z) < 1.1


def test_std_agrees_with_monte_carlo_scatter():
    """H_std (first-order propagation, MIMO) against the scatter over 40 repeated runs.

    The empirical variance per line from 40 runs has a relative std of about 1/sqrt(40)
    = 16 %; the median over ~100 lines of the ratio is then good to a few percent, so
    0.8-1.25 is a safe window that a wrong formula (e.g. missing the feedback term or the
    overlap correction) would leave.
    """
    robot = quiet(load_robot("slave"), noise_std_rad=2e-3)
    settings = SpectralSettings(nperseg=256)
    runs = []
    std2 = []
    for seed in range(40):
        exp = simulate_rig(robot, ExcitationSpec(band_hz=(1.0, 400.0)), 1000.0, 8.0, seed=seed)
        frf = estimate_frf(exp.d, exp.u, exp.y, exp.fs_hz, settings=settings, band_hz=(2, 300))
        runs.append(frf.H)
        std2.append(frf.H_std**2)
    runs = np.array(runs)
    emp = np.mean(np.abs(runs - runs.mean(axis=0)) ** 2, axis=0) * 40 / 39
    ratio = emp / np.mean(std2, axis=0)
    med = np.median(ratio, axis=-1)
    assert np.all((med > 0.8) & (med < 1.25)), med


def test_sensitivity_route_inverts_the_sensitivity():
    rng = np.random.default_rng(4)
    H = rng.standard_normal((3, 3, 5)) + 1j * rng.standard_normal((3, 3, 5))
    C = rng.standard_normal((3, 5)) + 1j * rng.standard_normal((3, 5))
    S = np.linalg.inv(np.eye(3) + C.T[:, :, None] * H.transpose(2, 0, 1))  # (I + C H)^-1
    assert np.allclose(sensitivity_route(S.transpose(1, 2, 0), C), H)


def test_multisine_info_coercion():
    info = MultisineInfo.coerce({"period_samples": 400, "lines_hz": [2.5, 5.0]}, 1000.0)
    assert info.bins.tolist() == [1, 2] and info.transient_periods == 1
    assert MultisineInfo.coerce(info, 1.0) is info
    with pytest.raises(FrfidError, match="multiples"):
        MultisineInfo.from_lines([2.6], 400, 1000.0)
    with pytest.raises(FrfidError, match="bins"):
        MultisineInfo(10, [6])


def test_bad_inputs_raise_one_line_errors():
    rng = np.random.default_rng(0)
    d = rng.standard_normal((1, 4000))
    u = rng.standard_normal((1, 4000, 1))
    y = rng.standard_normal((1, 4000, 1))
    bad_d = d.copy()
    bad_d[0, 5] = np.nan
    with pytest.raises(FrfidError, match="NaN"):
        estimate_frf(bad_d, u, y, 1000.0, label="rec.csv")
    with pytest.raises(FrfidError, match="rec.csv: excitation: zero variance"):
        estimate_frf(np.ones_like(d), u, y, 1000.0, label="rec.csv")
    with pytest.raises(FrfidError, match="record too short"):
        estimate_frf(d, u, y, 1000.0, settings=SpectralSettings(nperseg=8192))
    with pytest.raises(FrfidError, match="one experiment per input"):
        estimate_frf(d, np.repeat(u, 2, axis=2), y, 1000.0)
    with pytest.raises(FrfidError, match="expected d"):
        estimate_frf(d[0], u, y, 1000.0)
    with pytest.raises(FrfidError, match="multisine periods"):
        estimate_frf(d, u, y, 1000.0, multisine=MultisineInfo(2000, [3], 1))
    with pytest.raises(FrfidError, match="band_hz"):
        estimate_frf(d, u, y, 1000.0, band_hz=(600.0, 700.0))
    with pytest.raises(FrfidError, match="input channel 0: zero variance"):
        estimate_frf(d, np.zeros_like(u), y, 1000.0)
    with pytest.raises(FrfidError):
        SpectralSettings(window="nope")
    with pytest.raises(FrfidError):
        SpectralSettings(overlap=1.0)


def test_single_input_several_outputs_open_loop():
    """One experiment, one input, two outputs (an imported record): H = G_yd / G_ud."""
    rng = np.random.default_rng(2)
    r = rng.standard_normal((1, 40_000))
    u = signal.lfilter([1.0], [1.0, -0.3], r)  # the input is a filtered reference
    y1 = signal.lfilter([0.2, 0.1], [1.0], u)
    y2 = signal.lfilter([0.0, -0.5], [1.0], u) + 0.01 * rng.standard_normal(u.shape)
    y = np.stack([y1, y2], axis=-1)
    frf = estimate_frf(r, u[:, :, None], y, 100.0, settings=SpectralSettings(nperseg=512))
    assert frf.H.shape == (2, 1, frf.freq_hz.size) and frf.H_sens is None
    z = np.exp(2j * np.pi * frf.freq_hz / 100.0)
    truth = np.array([0.2 + 0.1 / z, -0.5 / z])
    err = np.abs(frf.H[:, 0] - truth)
    assert np.all(err < 5 * frf.H_std[:, 0] + 1e-3)  # leakage of the 2-tap FIR ~1e-4
    assert np.allclose(frf.S[0, 0], 1 / (1 - 0.3 / z), rtol=1e-2)


def test_chunked_segments_give_the_same_spectra(monkeypatch):
    import frfid.measure.welch as welch

    x = np.random.default_rng(5).standard_normal((2, 3, 20_000)).cumsum(axis=-1)
    settings = SpectralSettings(nperseg=1024)
    _, whole, k, _ = cross_spectra(x, 100.0, settings)
    monkeypatch.setattr(welch, "segment_batch", lambda n_ch, nper: 5)  # 5 segments per rfft
    _, chunked, k2, _ = cross_spectra(x, 100.0, settings)
    assert k == k2 == 38
    assert np.allclose(chunked, whole, rtol=0, atol=1e-13 * np.abs(whole).max())


def _estimator_record(n_exp: int = 2, n: int = 30_000):
    rng = np.random.default_rng(8)
    d = rng.standard_normal((n_exp, n))
    u = 0.5 * rng.standard_normal((n_exp, n, n_exp)) + d[:, :, None]
    return d, u, np.cumsum(u, axis=1) * 1e-3 + 1e-4 * rng.standard_normal(u.shape)


def test_kernel_threads_give_the_same_bits(monkeypatch):
    """The window blocks and the products' line blocks on 1, 2 or 3 worker threads: each
    element's operations are the same in the same order, so every output is bit-identical."""
    d, u, y = _estimator_record()
    settings = SpectralSettings(nperseg=512)
    outs = []
    for workers in ("1", "2", "3"):
        monkeypatch.setenv("FRFID_FFT_WORKERS", workers)
        outs.append(estimate_frf(d, u, y, 100.0, settings=settings))
    for other in outs[1:]:
        for name in ("H", "S", "PS", "coherence", "H_std"):
            assert np.array_equal(getattr(other, name), getattr(outs[0], name)), name


def test_accumulators_fed_in_parallel_threads_give_the_sequential_sums(monkeypatch):
    """Accumulators fed at once from several threads (as the rig's experiment threads do;
    their kernels then stay in the feeding thread) sum exactly what they sum fed in turn."""
    from concurrent.futures import ThreadPoolExecutor

    from frfid.measure.estimate import welch_accumulator

    monkeypatch.setenv("FRFID_FFT_WORKERS", "2")
    x = np.random.default_rng(9).standard_normal((4, 1, 40_000, 3))
    settings = SpectralSettings(nperseg=512)

    def fed(k: int):
        acc = welch_accumulator(1, 3, x.shape[2], 100.0, settings)
        for k0 in range(0, x.shape[2], 7000):
            acc.feed([x[k][:, k0 : k0 + 7000]])
        return acc.upper_sums()

    sequential = [fed(k) for k in range(4)]
    with ThreadPoolExecutor(4) as pool:
        parallel = list(pool.map(fed, range(4)))
    for a, b in zip(sequential, parallel, strict=True):
        assert np.array_equal(a, b)


@pytest.mark.parametrize("chunk", [1, 700, 1024, 1500, 4096, 19_999])
def test_streamed_chunks_give_the_one_shot_spectra(chunk):
    """Feeding a record chunk by chunk (any length, shorter or longer than a segment)
    carries the segments across chunks: the same segments and sums as one call."""
    from frfid.measure.estimate import welch_accumulator, welch_result

    x = np.random.default_rng(6).standard_normal((2, 3, 20_000)).cumsum(axis=-1)
    settings = SpectralSettings(nperseg=1024, overlap=0.3)
    _, whole, k, n_eff = cross_spectra(x, 100.0, settings)
    acc = welch_accumulator(2, 3, x.shape[-1], 100.0, settings)
    for k0 in range(0, x.shape[-1], chunk):
        acc.feed([x[:, :1, k0 : k0 + chunk].transpose(0, 2, 1),
                  x[:, 1:, k0 : k0 + chunk].transpose(0, 2, 1)])
    _, streamed, k2, n_eff2 = welch_result(acc, 100.0, settings)
    assert k2 == k and n_eff2 == n_eff and acc.n_samples == x.shape[-1]
    assert np.abs(streamed - whole).max() <= 1e-13 * np.abs(whole).max()


def test_inf_and_nan_anywhere_are_refused():
    """The O(1)-pass input check sees a bad sample wherever it is (also in the tail no
    segment uses) and names the signal."""
    rng = np.random.default_rng(0)
    d = rng.standard_normal((1, 4100))
    u = rng.standard_normal((1, 4100, 1))
    y = rng.standard_normal((1, 4100, 1))
    for name, arr, value in (("input", u, np.inf), ("output", y, -np.inf), ("output", y, np.nan)):
        bad = arr.copy()
        bad.reshape(-1)[-1] = value
        args = (d, bad, y) if name == "input" else (d, u, bad)
        with pytest.raises(FrfidError, match=f"{name}: expected finite"):
            estimate_frf(*args, 1000.0, settings=SpectralSettings(nperseg=512))


@pytest.mark.parametrize("chunk", [700, 4100])
def test_checks_see_one_differing_sample_anywhere(chunk):
    """WelchAccumulator.checks() (the O(1)-pass input check, from sum |v - first sample|)
    says a channel varies exactly when numpy's max > min, wherever the one differing sample
    is (first sample, a segment, the tail no segment uses), fed in one piece or in chunks."""
    from frfid.measure.estimate import welch_accumulator

    settings = SpectralSettings(nperseg=512)
    for where in (0, 1, 2000, 4099):
        x = np.full((1, 3, 4100), 3.7)
        x[0, 0] = np.random.default_rng(where).standard_normal(4100)
        x[0, 1, where] = np.nextafter(3.7, 4.0)  # one ulp off: still "varies"
        acc = welch_accumulator(1, 3, 4100, 1000.0, settings)
        for k in range(0, 4100, chunk):
            acc.feed([x[:, :, k : k + chunk].transpose(0, 2, 1)])
        varies, finite = acc.checks()
        truth = x.max(axis=-1) > x.min(axis=-1)
        assert np.array_equal(varies, truth) and truth[0, 1] and not truth[0, 2], where
        assert finite.all()


def test_line_estimates_equal_the_numpy_formulas():
    """The compiled per-line assembly (WelchAccumulator.estimate_lines, read straight from
    the block-laid sums) gives welch_from_spectra's outputs (numpy on the (C, C, F) sums) to
    rounding: experiments in a permuted order, lines without excitation power in one
    experiment left out, and a singular S refused with the same error."""
    from frfid.measure.estimate import frf_from_accumulator, welch_accumulator

    d, u, y = _estimator_record(3)
    settings = SpectralSettings(nperseg=512)
    acc = welch_accumulator(3, 7, d.shape[1], 100.0, settings, n_in=3)
    acc.feed([d[:, :, None], u, y])
    B = acc._acc.shape[-1]  # lines a block of the sums' layout
    for f in range(40, 45):  # G_dd (pair 0) of experiment 1 = 0 on lines 40-44
        acc._acc[1, f // B, 0, :, f % B] = 0.0
    order = np.array([2, 0, 1])
    ctrl = lambda f: np.full((3, f.size), 2.0 + 1j)  # noqa: E731
    assert acc.compiled
    fast = frf_from_accumulator(acc, 100.0, 3, order, settings=settings, controller_frf=ctrl)
    acc.compiled = False
    ref = frf_from_accumulator(acc, 100.0, 3, order, settings=settings, controller_frf=ctrl)
    assert np.array_equal(fast.freq_hz, ref.freq_hz) and fast.freq_hz.size == 257 - 2 - 5
    # two LU inverses of S agree to ~eps cond(S) (cond up to 4e3 on this short record):
    # per line, 10 eps cond(S) of each array's peak
    tol = 10 * np.finfo(float).eps * np.linalg.cond(ref.S.transpose(2, 0, 1))
    for name in ("H", "H_sens", "S", "PS", "coherence", "H_std"):
        a, b = getattr(fast, name), getattr(ref, name)
        assert np.all(np.abs(a - b).max(axis=(0, 1)) <= tol * np.abs(b).max()), name
    acc.compiled = True
    pidx = {(a, b): p for p, (a, b) in enumerate(zip(acc._pa, acc._pb, strict=True))}
    for a in (1, 2, 3):  # G_ud of experiment 0 (input 1's) = 0 on line 60: S singular
        acc._acc[0, 60 // B, pidx[0, a], :, 60 % B] = 0.0
    for compiled in (True, False):
        acc.compiled = compiled
        with pytest.raises(FrfidError, match="singular"):
            frf_from_accumulator(acc, 100.0, 3, order, settings=settings)


def test_a_reused_accumulator_block_starts_from_zero():
    """The sums' block of a collected accumulator is reused by the next one of its size
    (no fresh pages): zeroed, so an estimate after another equals the estimate alone."""
    import gc

    from frfid.measure import welch

    d, u, y = _estimator_record(2)
    settings = SpectralSettings(nperseg=512)
    alone = estimate_frf(d, u, y, 100.0, settings=settings)
    gc.collect()
    spare = welch._SPARE["block"]
    assert spare is not None  # the estimate's accumulator gave its block back
    estimate_frf(d[::-1], u[::-1], y[::-1] * 3.0, 100.0, settings=settings, excited=[1, 0])
    again = estimate_frf(d, u, y, 100.0, settings=settings)
    for name in ("H", "S", "PS", "coherence", "H_std"):
        assert np.array_equal(getattr(again, name), getattr(alone, name)), name


def test_an_accumulator_collected_while_the_spares_are_taken_does_not_deadlock():
    """An accumulator in a reference cycle (a traceback's frames hold one after an error)
    gives its blocks back whenever the cyclic collector runs, which can be while the same
    thread holds the spares' lock (the collector runs on an allocation, e.g. inside
    _give_back's loop): the lock must be reentrant (a plain Lock hung there; hos26)."""
    import gc
    import threading

    from frfid.measure import welch
    from frfid.measure.estimate import welch_accumulator

    acc = welch_accumulator(1, 3, 4096, 100.0, SpectralSettings(nperseg=512))
    cycle: list = [acc]
    cycle.append(cycle)  # freed by the cyclic collector only
    del acc, cycle

    def collect_under_the_lock() -> None:
        with welch._SPARE_LOCK:
            gc.collect()  # the finalizer gives the block back in this thread

    t = threading.Thread(target=collect_under_the_lock, daemon=True)
    t.start()
    t.join(60)  # returns at once unless it deadlocked
    assert not t.is_alive(), "deadlock: the accumulator's finalizer waits for the lock"
    assert welch._SPARE["block"] is not None

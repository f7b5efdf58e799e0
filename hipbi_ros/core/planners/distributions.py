"""Sampling distributions for the iCEM engine.

- :class:`DirichletSchedule`: HiPBI's ``q(beta; alpha) = Dir(alpha)`` over temperatures, one
  Dirichlet per schedule segment (S = 1 is the paper: weights constant over the look-ahead).
  Refit by Minka's method (:mod:`hipbi_ros.core.dirichlet`).
- :class:`ColoredGaussian`: iCEM-MPC's Gaussian over action sequences with coloured (1/f^gamma)
  noise in time (Pinneri et al. 2020, Sec. 3.1), clipped to the acceleration limits.
"""

from __future__ import annotations

import numpy as np

from hipbi_ros.core import dirichlet
from hipbi_ros.core.exceptions import check_range


class DirichletSchedule:
    """S independent Dirichlets over E temperatures.

    Args:
        alpha0: (E,) initial concentration (the prior; uniform mean by default).
        segments: S, number of piecewise-constant weight vectors over the horizon.
        s_min: precision floor (never collapse); s_max: precision cap.
        warm_precision: cap on the precision when warm-starting the next cycle, so that the
            planner keeps exploring around the previous solution.
        prior_mix: share of the prior ``alpha0`` mixed into the warm start,
            ``alpha <- (1 - prior_mix) alpha_capped + prior_mix alpha0``. The Dirichlet analogue
            of iCEM resetting its spread each step: a mean that converged to a corner of the
            simplex (concentrations ~0.01) would otherwise never sample the other experts again.
    """

    def __init__(
        self, alpha0, segments=1, s_min=2.0, s_max=500.0, warm_precision=50.0, prior_mix=0.0
    ):
        self.alpha0 = dirichlet.check_concentration(alpha0, "alpha0")
        check_range("segments", segments, 1)
        check_range("s_min", s_min, 0.0, low_open=True)
        check_range("s_max", s_max, s_min)
        check_range("warm_precision", warm_precision, s_min)
        check_range("prior_mix", prior_mix, 0.0, 1.0)
        self.prior_mix = float(prior_mix)
        self.S = int(segments)
        self.s_min, self.s_max, self.warm_precision = s_min, s_max, warm_precision
        self.reset()

    def reset(self):
        self.alpha = np.tile(self.alpha0, (self.S, 1))

    def sample(self, n, rng) -> np.ndarray:
        """(n, S, E) temperatures."""
        return np.stack([dirichlet.sample(a, n, rng) for a in self.alpha], axis=1)

    def mean_sample(self) -> np.ndarray:
        return self.alpha / self.alpha.sum(axis=1, keepdims=True)

    def fit(self, elites, momentum):
        for s in range(self.S):
            r = dirichlet.fit(
                elites[:, s], self.alpha[s], s_min=self.s_min, s_max=self.s_max
            ).alpha
            self.alpha[s] = (1.0 - momentum) * r + momentum * self.alpha[s]

    def shift_samples(self, x):
        # Schedules move one segment earlier; the last segment repeats.
        return np.concatenate([x[:, 1:], x[:, -1:]], axis=1) if self.S > 1 else x

    def warm_start(self):
        if self.S > 1:
            self.alpha = np.concatenate([self.alpha[1:], self.alpha[-1:]], axis=0)
        s = self.alpha.sum(axis=1, keepdims=True)
        capped = self.alpha / s * np.clip(s, self.s_min, self.warm_precision)
        self.alpha = (1.0 - self.prior_mix) * capped + self.prior_mix * self.alpha0


def colored_noise(exponent: float, shape: tuple, rng) -> np.ndarray:
    """Gaussian noise with power spectral density ~ 1/f^exponent along the last axis.

    Unit variance per sample path (normalised); exponent 0 is white noise. Returns ``shape``.
    """
    H = shape[-1]
    f = np.fft.rfftfreq(H)
    f[0] = f[1] if H > 1 else 1.0
    scale = f ** (-exponent / 2.0)
    spec_shape = shape[:-1] + (f.shape[0],)
    spec = (rng.standard_normal(spec_shape) + 1j * rng.standard_normal(spec_shape)) * scale
    x = np.fft.irfft(spec, n=H, axis=-1)
    # Normalise by the RMS (not the per-path std about its own mean, which would leave the
    # low-frequency offset in and inflate the variance across samples by ~20% at exponent 2).
    rms = np.sqrt(np.mean(x * x, axis=-1, keepdims=True))
    return x / np.where(rms > 0, rms, 1.0)


class ColoredGaussian:
    """Gaussian over action sequences (H, n) with coloured noise in time.

    Args:
        horizon: H; dof: n.
        a_max: (n,) clipping bound.
        std_init: (n,) initial standard deviation [unit/s^2].
        noise_exponent: coloured-noise exponent (iCEM default 2.0).
    """

    def __init__(self, horizon, dof, a_max, std_init, noise_exponent=2.0):
        self.H, self.n = int(horizon), int(dof)
        self.a_max = np.broadcast_to(np.asarray(a_max, float), (self.n,))
        self.std_init = np.broadcast_to(np.asarray(std_init, float), (self.n,))
        self.exponent = float(check_range("noise_exponent", noise_exponent, 0.0))
        self.reset()

    def reset(self):
        self.mean = np.zeros((self.H, self.n))
        self.std = np.tile(self.std_init, (self.H, 1))

    def sample(self, n, rng) -> np.ndarray:
        """(n, H, dof) clipped action sequences."""
        eps = np.swapaxes(colored_noise(self.exponent, (n, self.n, self.H), rng), 1, 2)
        return np.clip(self.mean + self.std * eps, -self.a_max, self.a_max)

    def mean_sample(self):
        return np.clip(self.mean, -self.a_max, self.a_max)

    def fit(self, elites, momentum):
        self.mean = (1 - momentum) * elites.mean(axis=0) + momentum * self.mean
        self.std = (1 - momentum) * elites.std(axis=0) + momentum * self.std

    def shift_samples(self, x):
        return np.concatenate([x[:, 1:], np.zeros_like(x[:, :1])], axis=1)

    def warm_start(self):
        # Shifted mean (the previous plan one step on), fresh spread (iCEM's shift init).
        self.mean = np.concatenate([self.mean[1:], np.zeros((1, self.n))], axis=0)
        self.std = np.tile(self.std_init, (self.H, 1))

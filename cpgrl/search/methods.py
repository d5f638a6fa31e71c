"""Black-box searches over the eight feedback gains behind one ask / tell interface.

A method proposes a generation of candidate gain vectors (:meth:`SearchMethod.ask`,
``(P, 8)``), is told their returns (:meth:`SearchMethod.tell`, higher is better) and
names the point the run walk-tests (:meth:`SearchMethod.center`: its distribution's
mean, or the best candidate so far). Its whole state (its library's object and its own
generator) pickles, so a checkpoint resumes it exactly.

============  ==========================================  ============================
kind          method                                      from
============  ==========================================  ============================
``cmaes``     CMA-ES (Hansen), optionally IPOP restarts   ``cma`` (its ask / tell; the
              (Auger & Hansen 2005: popsize doubled at    restart rule, a few lines
              each ``es.stop()``)                          here: ``cma.fmin`` restarts
                                                          only inside its own loop)
``random``    random search: candidates uniform in a box  numpy (nothing to reuse)
``ars``       Augmented Random Search V1-t (Mania et al.   here (no maintained package)
              2018): N directions, top b, reward scaling
``pgpe``      PGPE with symmetric sampling and sigma      here (evotorch has it, but
              adaptation (Sehnke et al. 2010)             installs ray; 40 lines)
``bo``        Bayesian optimisation: optuna's GPSampler   ``optuna`` (the GP, its
              (a GP with log expected improvement)        acquisition and optimiser)
============  ==========================================  ============================
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from cpgrl.algos.cpg_ac.parts import Registry
from cpgrl.validation import check_choice, check_float, check_int

SEARCHES = Registry("search")


class SearchMethod(ABC):
    """One black-box search over ``dim`` parameters in the box ``[-bound, bound]``.

    Args:
        cfg: its ``Config``; x0: the start point (the actor's initial gains); bound: the
        box; seed: the run's seed (each method derives its own generator from it)."""

    kind: ClassVar[str]
    Config: ClassVar[type]

    def __init__(self, cfg, x0: np.ndarray, bound: float, seed: int):
        self.cfg, self.bound = cfg, float(bound)
        self.x0 = np.clip(np.asarray(x0, dtype=np.float64), -bound, bound)

    @abstractmethod
    def ask(self) -> np.ndarray:
        """The next generation's candidates, ``(P, dim)``, inside the box."""

    @abstractmethod
    def tell(self, x: np.ndarray, returns: np.ndarray) -> None:
        """The returns of the candidates ``x`` the last :meth:`ask` gave."""

    @abstractmethod
    def center(self) -> np.ndarray:
        """The point the run walk-tests after each generation, inside the box."""

    def _clip(self, x):
        return np.clip(x, -self.bound, self.bound)


# ---------------------------------------------------------------- CMA-ES


@dataclass
class CMAESMethodConfig:
    """``search=cmaes``.

    Args:
        sigma0: initial step size (gain units); popsize: candidates per generation
            (None: cma's default, 10 for 8 dims); restarts: ``"none"`` or ``"ipop"``
            (a fresh CMA-ES from x0, popsize times ``incpopsize``, whenever
            ``es.stop()`` fires; at most ``max_restarts``).
    """

    kind: str = "cmaes"
    sigma0: float = 1.0
    popsize: int | None = None
    restarts: str = "none"
    incpopsize: int = 2
    max_restarts: int = 9

    def __post_init__(self):
        check_float("search.sigma0", self.sigma0, 0.0, lo_open=True)
        if self.popsize is not None:
            check_int("search.popsize", self.popsize, 2, 10_000)
        check_choice("search.restarts", self.restarts, ("none", "ipop"))
        check_int("search.incpopsize", self.incpopsize, 1)
        check_int("search.max_restarts", self.max_restarts, 0)


@SEARCHES.register
class CMAES(SearchMethod):
    kind = "cmaes"
    Config = CMAESMethodConfig

    def __init__(self, cfg, x0, bound, seed):
        super().__init__(cfg, x0, bound, seed)
        if cfg.sigma0 > 2 * bound:
            raise ValueError(f"search.sigma0={cfg.sigma0:g} is wider than the whole box "
                             f"[-{bound:g}, {bound:g}]: lower it")  # fmt: skip
        self.seed, self.restarts = int(seed), 0
        self.es = self._make(cfg.popsize, self.seed + 1)

    def _make(self, popsize, seed):
        import cma

        # its own generator (cma draws every sample through ``randn``; the default is
        # numpy's global one, which anything else in the process moves): the same
        # stream cma's ``seed`` would give, kept in the pickled state
        opts = {"seed": seed, "bounds": [-self.bound, self.bound], "verbose": -9,
                "randn": np.random.RandomState(seed).randn}  # fmt: skip
        if popsize is not None:
            opts["popsize"] = popsize
        return cma.CMAEvolutionStrategy(self.x0, self.cfg.sigma0, opts)

    def ask(self):
        return np.asarray(self.es.ask())

    def tell(self, x, returns):
        self.es.tell(list(x), [-float(r) for r in returns])
        c = self.cfg
        if c.restarts == "ipop" and self.restarts < c.max_restarts and self.es.stop():
            self.restarts += 1
            self.es = self._make(self.es.popsize * c.incpopsize, self.seed + 1 + 1000 * self.restarts)

    def center(self):
        return self._clip(self.es.mean)


# ---------------------------------------------------------------- random search


@dataclass
class RandomConfig:
    """``search=random``: ``popsize`` candidates per generation, uniform in
    ``[-scale, scale]^8``; the center is the best candidate so far."""

    kind: str = "random"
    popsize: int = 10
    scale: float = 3.0

    def __post_init__(self):
        check_int("search.popsize", self.popsize, 1)
        check_float("search.scale", self.scale, 0.0, lo_open=True)


@SEARCHES.register
class RandomSearch(SearchMethod):
    kind = "random"
    Config = RandomConfig

    def __init__(self, cfg, x0, bound, seed):
        super().__init__(cfg, x0, bound, seed)
        self.rng = np.random.default_rng([int(seed), 35])
        self.best, self.best_return = self.x0.copy(), -np.inf

    def ask(self):
        s = min(self.cfg.scale, self.bound)
        return self.rng.uniform(-s, s, size=(self.cfg.popsize, len(self.x0)))

    def tell(self, x, returns):
        k = int(np.argmax(returns))
        if returns[k] > self.best_return:
            self.best, self.best_return = np.array(x[k]), float(returns[k])

    def center(self):
        return self._clip(self.best)


# ---------------------------------------------------------------- ARS


@dataclass
class ARSConfig:
    """``search=ars`` (Mania, Guy & Recht 2018, V1-t): ``directions`` Gaussian
    directions per generation, each tried at ``theta +- noise * delta`` (popsize twice
    ``directions``); the ``top`` directions by ``max(r+, r-)`` move ``theta`` by
    ``step / (top * sigma_R) * sum (r+ - r-) delta``, sigma_R the std of their returns."""

    kind: str = "ars"
    directions: int = 8
    top: int = 4
    step: float = 0.3
    noise: float = 0.3

    def __post_init__(self):
        check_int("search.directions", self.directions, 1)
        check_int("search.top", self.top, 1, self.directions)
        check_float("search.step", self.step, 0.0, lo_open=True)
        check_float("search.noise", self.noise, 0.0, lo_open=True)


@SEARCHES.register
class ARS(SearchMethod):
    kind = "ars"
    Config = ARSConfig

    def __init__(self, cfg, x0, bound, seed):
        super().__init__(cfg, x0, bound, seed)
        self.rng = np.random.default_rng([int(seed), 36])
        self.theta = self.x0.copy()
        self.delta = None

    def ask(self):
        self.delta = self.rng.standard_normal((self.cfg.directions, len(self.theta)))
        nu = self.cfg.noise
        return self._clip(np.concatenate([self.theta + nu * self.delta,
                                          self.theta - nu * self.delta]))  # fmt: skip

    def tell(self, x, returns):
        n = self.cfg.directions
        r = np.asarray(returns, dtype=np.float64)
        rp, rm = r[:n], r[n:]
        top = np.argsort(-np.maximum(rp, rm), kind="stable")[: self.cfg.top]
        sigma_r = np.concatenate([rp[top], rm[top]]).std()
        if sigma_r > 0:
            step = self.cfg.step / (len(top) * sigma_r)
            self.theta = self._clip(self.theta + step * ((rp[top] - rm[top]) @ self.delta[top]))

    def center(self):
        return self.theta


# ---------------------------------------------------------------- PGPE


@dataclass
class PGPEConfig:
    """``search=pgpe`` (Sehnke et al. 2010, symmetric sampling with reward
    normalisation): ``pairs`` perturbations ``eps ~ N(0, diag sigma^2)`` per generation,
    each tried at ``mu +- eps``; ``mu += lr_mu sum eps (r+ - r-) / (2m - r+ - r-)`` and
    ``sigma += lr_sigma sum ((r+ + r-)/2 - b) / (m - b) (eps^2 - sigma^2) / sigma``, with
    ``m`` the best return so far and ``b`` a moving-average baseline; sigma kept in
    ``[sigma_min, bound]``."""

    kind: str = "pgpe"
    pairs: int = 5
    sigma0: float = 1.0
    lr_mu: float = 0.2
    lr_sigma: float = 0.1
    baseline_decay: float = 0.9
    sigma_min: float = 0.01

    def __post_init__(self):
        check_int("search.pairs", self.pairs, 1)
        for key in ("sigma0", "lr_mu", "lr_sigma", "sigma_min"):
            check_float(f"search.{key}", getattr(self, key), 0.0, lo_open=True)
        check_float("search.baseline_decay", self.baseline_decay, 0.0, 1.0, hi_open=True)


@SEARCHES.register
class PGPE(SearchMethod):
    kind = "pgpe"
    Config = PGPEConfig

    def __init__(self, cfg, x0, bound, seed):
        super().__init__(cfg, x0, bound, seed)
        self.rng = np.random.default_rng([int(seed), 37])
        self.mu = self.x0.copy()
        self.sigma = np.full(len(self.mu), min(cfg.sigma0, bound))
        self.baseline, self.best = None, -np.inf
        self.eps = None

    def ask(self):
        self.eps = self.rng.standard_normal((self.cfg.pairs, len(self.mu))) * self.sigma
        return self._clip(np.concatenate([self.mu + self.eps, self.mu - self.eps]))

    def tell(self, x, returns):
        c, n = self.cfg, self.cfg.pairs
        r = np.asarray(returns, dtype=np.float64)
        rp, rm = r[:n], r[n:]
        self.best = max(self.best, float(r.max()))
        mean = float(r.mean())
        b = mean if self.baseline is None else self.baseline
        m = self.best
        denom_mu = 2 * m - rp - rm
        ok = denom_mu > 1e-12
        if ok.any():
            self.mu = self._clip(self.mu + c.lr_mu * ((rp - rm)[ok] / denom_mu[ok]) @ self.eps[ok])
        if m - b > 1e-12:
            s = ((rp + rm) / 2 - b) / (m - b)
            grad = s @ ((self.eps**2 - self.sigma**2) / self.sigma)
            self.sigma = np.clip(self.sigma + c.lr_sigma * grad, c.sigma_min, self.bound)
        self.baseline = mean if self.baseline is None else (
            c.baseline_decay * self.baseline + (1 - c.baseline_decay) * mean)  # fmt: skip

    def center(self):
        return self.mu


# ---------------------------------------------------------------- Bayesian optimisation


@dataclass
class BOConfig:
    """``search=bo``: optuna's ``GPSampler`` (a Gaussian process, log expected
    improvement) over the box; ``popsize`` trials asked per generation (each fits the
    GP anew: its cost grows with the trials, so ``max_trials`` ends the search there);
    the first ``startup`` trials are the sampler's quasi-random ones. The center is the
    best trial so far."""

    kind: str = "bo"
    popsize: int = 5
    startup: int = 10
    max_trials: int = 300

    def __post_init__(self):
        check_int("search.popsize", self.popsize, 1)
        check_int("search.startup", self.startup, 1)
        check_int("search.max_trials", self.max_trials, 1)


@SEARCHES.register
class BO(SearchMethod):
    kind = "bo"
    Config = BOConfig

    def __init__(self, cfg, x0, bound, seed):
        import optuna

        super().__init__(cfg, x0, bound, seed)
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        sampler = optuna.samplers.GPSampler(seed=int(seed), n_startup_trials=cfg.startup)
        self.study = optuna.create_study(direction="maximize", sampler=sampler)
        self.space = {f"a{i + 1}": optuna.distributions.FloatDistribution(-bound, bound)
                      for i in range(len(self.x0))}  # fmt: skip
        self.study.enqueue_trial({k: float(v) for k, v in zip(self.space, self.x0)})
        self.pending = []

    @property
    def done(self) -> bool:
        return len(self.study.trials) >= self.cfg.max_trials

    def ask(self):
        self.pending = [self.study.ask(self.space) for _ in range(self.cfg.popsize)]
        return np.array([[t.params[k] for k in self.space] for t in self.pending])

    def tell(self, x, returns):
        for t, r in zip(self.pending, returns):
            self.study.tell(t, float(r))
        self.pending = []

    def center(self):
        import optuna

        if not self.study.get_trials(states=(optuna.trial.TrialState.COMPLETE,)):
            return self.x0.copy()
        best = self.study.best_trial
        return self._clip(np.array([best.params[k] for k in self.space]))

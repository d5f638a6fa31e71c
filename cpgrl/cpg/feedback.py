"""The linear actor of the CPG-actor-critic: ``u = W_act y + Feed(S; a)``.

Sato, Nakamura & Ishii (2002) eq. (5) with the structured feedback of eq. (10) (model spec
``docs/spec/taga_biped.md`` section 4): eight gains ``a1..a8`` feed the flexor neurons, the
extensors get the negative. ``W_act`` (12x12, zero by default, optionally learnable) is the
paper's named future work: learning the CPG's internal weights.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from cpgrl.cpg import matsuoka
from cpgrl.validation import check_choice, check_float, check_int

PRESETS = ("taga", "zero", "random_small")
FLOAT32_MAX = float(torch.finfo(torch.float32).max)


@dataclass
class ActorConfig:
    """Initial gains and what is learned.

    Args:
        preset: ``"taga"`` (Taga's hand-tuned gains), ``"zero"``, or ``"random_small"``
            (uniform in ``[-random_scale, random_scale]``, seeded by ``seed``).
        gains: eight numbers overriding the preset (``None``: use the preset).
        random_scale: half-width of the ``random_small`` draw, in this model's scale
            (the paper's "small random values"; the paper's scale is 1/10 of this one).
        seed: seed of the ``random_small`` draw.
        learn_w_act: also learn the 12x12 ``W_act``.
        w_act: its initial value (``None``: zero), e.g. a learned one replayed.
        w_act_entries: which entries of ``W_act`` learning may change: ``"all"``, or
            ``"couplings"`` (only those between neurons of different oscillators: the
            mutual inhibition and self-connections inside each flexor-extensor pair, what
            makes a pair an oscillator, stay at their initial value).
        w_act_bound: the learned ``W_act`` is kept within this distance of its initial
            value, entry by entry (``None``: unbounded). ``"couplings"`` keeps each
            oscillator's own weights; the couplings between oscillators still move, within
            the bound, so whether the CPG still oscillates is measured
            (``cpgrl.cpg.network.free_oscillation``), not guaranteed.
        gain_box: the learned gains are clipped to ``[-gain_box, gain_box]``.
    """

    preset: str = "random_small"
    gains: list[float] | None = None
    random_scale: float = 0.5
    seed: int = 0
    learn_w_act: bool = False
    w_act: list[list[float]] | None = None
    w_act_entries: str = "all"
    w_act_bound: float | None = None
    gain_box: float = 10.0

    def __post_init__(self):
        check_choice("actor.preset", self.preset, PRESETS)
        check_float("actor.random_scale", self.random_scale, 0.0)
        check_int("actor.seed", self.seed, 0, 2**32 - 1)  # torch's generator keeps 32 bits
        check_float("actor.gain_box", self.gain_box, 0.0, lo_open=True)
        check_choice("actor.w_act_entries", self.w_act_entries, ("all", "couplings"))
        if self.w_act_bound is not None:
            check_float("actor.w_act_bound", self.w_act_bound, 0.0)
        if self.gains is not None:
            initial_gains(self)  # wrong length or a non-finite gain: refused here, up front
        if self.w_act is not None:
            w = torch.as_tensor(self.w_act, dtype=torch.float64)
            if w.shape != (matsuoka.N_NEURONS, matsuoka.N_NEURONS) or not torch.isfinite(w).all():
                raise ValueError(
                    f"actor.w_act must be a finite 12x12 matrix, got shape {tuple(w.shape)}"
                )


def initial_gains(config: ActorConfig) -> torch.Tensor:
    """The eight initial gains of ``config``, validated.

    Raises:
        ValueError: an unknown preset, gains of the wrong length, or a non-finite gain.
    """
    if config.gains is not None:
        gains = [float(g) for g in config.gains]
        if len(gains) != 8:
            raise ValueError(f"actor.gains needs 8 numbers (a1..a8), got {len(gains)}: {gains}")
        bad = [i + 1 for i, g in enumerate(gains) if not math.isfinite(g)]
        if bad:
            raise ValueError(f"actor.gains has non-finite values at a{bad}: {gains}")
        # the actor holds float32: 1e300 is finite here and inf there
        bad = [i + 1 for i, g in enumerate(gains) if abs(g) > FLOAT32_MAX]
        if bad:
            raise ValueError(f"actor.gains has values at a{bad} beyond float32's range "
                             f"(+-{FLOAT32_MAX:.3g}), which the actor computes in: {gains}")  # fmt: skip
        return torch.tensor(gains, dtype=torch.float32)
    if config.preset == "taga":
        return torch.tensor(matsuoka.TAGA_GAINS, dtype=torch.float32)
    if config.preset == "zero":
        return torch.zeros(8)
    if config.preset == "random_small":
        g = torch.Generator().manual_seed(int(config.seed))
        return (torch.rand(8, generator=g) * 2 - 1) * config.random_scale
    raise ValueError(f"unknown actor preset {config.preset!r}; choose one of {PRESETS}")


class FeedbackActor(nn.Module):
    """``u = y @ W_act.T + S @ A(a).T``: the actor over the virtual system's state.

    Args:
        config: :class:`ActorConfig`.
    """

    def __init__(self, config: ActorConfig | None = None):
        super().__init__()
        self.config = config or ActorConfig()
        self.gains = nn.Parameter(initial_gains(self.config))
        w_act = torch.zeros(matsuoka.N_NEURONS, matsuoka.N_NEURONS)
        if self.config.w_act is not None:
            w_act = torch.as_tensor(self.config.w_act, dtype=torch.float32)
        if self.config.learn_w_act:
            self.w_act = nn.Parameter(w_act)
            self.register_buffer("w_act_init", w_act.clone(), persistent=False)  # from the config
            self.register_buffer(
                "w_act_mask", w_act_mask(self.config.w_act_entries), persistent=False
            )
        else:
            self.register_buffer("w_act", w_act)
        self.register_buffer("basis", torch.as_tensor(matsuoka.FEEDBACK_BASIS, dtype=torch.float32))

    def forward(self, sensors: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        if sensors.shape[-1] != 8 or y.shape[-1] != matsuoka.N_NEURONS:
            raise ValueError(
                f"FeedbackActor wants sensors (..., 8) and y (..., 12), got "
                f"{tuple(sensors.shape)} and {tuple(y.shape)}"
            )
        feed = matsuoka.structured_feedback(sensors, self.gains, self.basis)
        return feed + matsuoka.batch_invariant_matvec(self.w_act, y)

    def with_gains(
        self, sensors: torch.Tensor, y: torch.Tensor, gains: torch.Tensor
    ) -> torch.Tensor:
        """The actor's output with other gains, ``(..., 8)`` matching ``sensors``' leading
        dimensions (one set per row; ``(8,)`` for all), and its own ``W_act``: the rollouts
        of parameter-space exploration (``algo.exploration=gains``)."""
        feed = matsuoka.feedback_per_row(sensors, gains, self.basis)
        return feed + matsuoka.batch_invariant_matvec(self.w_act, y)

    @torch.no_grad()
    def clip_(self) -> None:
        """Project the gains onto the box ``[-gain_box, gain_box]``, and a learned
        ``W_act`` onto its allowed entries and bound (``w_act_entries``, ``w_act_bound``)."""
        self.gains.clamp_(-self.config.gain_box, self.config.gain_box)
        if self.config.learn_w_act and (self.config.w_act_entries != "all"
                                        or self.config.w_act_bound is not None):  # fmt: skip
            change = (self.w_act - self.w_act_init) * self.w_act_mask
            if self.config.w_act_bound is not None:
                change.clamp_(-self.config.w_act_bound, self.config.w_act_bound)
            self.w_act.copy_(self.w_act_init + change)


def w_act_mask(entries: str) -> torch.Tensor:
    """``(12, 12)`` ones where learning may change ``W_act``: everywhere (``"all"``) or
    between neurons of different oscillators (``"couplings"``; neurons ``2i, 2i + 1`` are
    oscillator ``i``'s flexor and extensor)."""
    n = matsuoka.N_NEURONS
    if entries == "all":
        return torch.ones(n, n)
    osc = torch.arange(n) // 2
    return (osc[:, None] != osc[None, :]).float()


class FeedbackPopulation(nn.Module):
    """One set of gains per sub-env of a batch: ``u_i = Feed(S_i; a_i)`` (``W_act = 0``), the
    rows' arithmetic the same as :class:`FeedbackActor`'s with each row's gains (so a
    population evaluated side by side acts as each member alone; CMA-ES uses it).

    Args:
        gains: ``(P, 8)``.
    """

    def __init__(self, gains: torch.Tensor):
        super().__init__()
        self.register_buffer("gains", torch.as_tensor(gains, dtype=torch.float32).reshape(-1, 8))
        self.register_buffer("basis", torch.as_tensor(matsuoka.FEEDBACK_BASIS, dtype=torch.float32))

    def forward(self, sensors: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
        return matsuoka.feedback_per_row(sensors, self.gains, self.basis)


def make_actor_module(actor: nn.Module, out_key="action") -> TensorDictModule:
    """The actor (a :class:`FeedbackActor` or a :class:`FeedbackPopulation`) as a
    ``TensorDictModule``: ``("sensors", ("cpg", "y")) -> out_key``."""
    return TensorDictModule(actor, in_keys=["sensors", ("cpg", "y")], out_keys=[out_key])

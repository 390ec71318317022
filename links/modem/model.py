"""Link parameter models: modem, jitter and loss models, validated on construction.

Everything here is plain data (frozen pydantic v2 models). The random
behaviour lives in :mod:`links.modem.network`, which draws from these descriptions.

Units are in the field names (``_bps``, ``_mps``, ``_ms``, ``_m``, ``_bytes``).
``float('inf')`` is allowed where an ideal channel needs it (bitrate,
propagation speed); NaN never is.

Validate a plain mapping (from YAML) with :func:`parse_link_params`: errors are
:class:`links.errors.LinkConfigError` whose message names the field with your
prefix, e.g. ``network.bitrate_bps: Input should be greater than 0, got -5``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from links.errors import LinkConfigError, format_validation_error

Probability = Annotated[float, Field(ge=0.0, le=1.0, allow_inf_nan=False)]
NonNegativeFinite = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
PositiveFinite = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]


class _Frozen(BaseModel):
    """Frozen base; unknown fields are errors.

    Direct construction raises pydantic's ``ValidationError`` (so these models
    nest cleanly inside the scenario config models, which report full field
    paths); the entry points of this package (:func:`parse_link_params`,
    :func:`links.modem.presets.resolve_link`) turn it into ``LinkConfigError``.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")


class _StrictFrozen(_Frozen):
    """A jitter or loss model: numbers must be numbers (``"0.1"`` or ``true`` for a probability are refused;
    an integer is a number)."""

    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


# --------------------------------------------------------------------------- jitter


class NoJitter(_StrictFrozen):
    """No jitter: the delay is exactly serialization + propagation + latency."""

    kind: Literal["none"] = "none"


class UniformJitter(_StrictFrozen):
    """Extra delay uniform on ``[0, width_ms]`` (mean ``width/2``, std ``width/sqrt(12)``)."""

    kind: Literal["uniform"] = "uniform"
    width_ms: NonNegativeFinite


class NormalJitter(_StrictFrozen):
    """Extra delay normal(``mean_ms``, ``sigma_ms``) truncated to ``>= 0`` (by resampling).

    With ``mean_ms`` a few ``sigma_ms`` above zero the truncation is negligible;
    with ``mean_ms = 0`` it is a half-normal distribution.
    """

    kind: Literal["normal"] = "normal"
    sigma_ms: NonNegativeFinite
    mean_ms: NonNegativeFinite = 0.0


class ExponentialJitter(_StrictFrozen):
    """Extra delay exponential with mean ``mean_ms`` (std equals the mean)."""

    kind: Literal["exponential"] = "exponential"
    mean_ms: NonNegativeFinite


Jitter = Annotated[
    Union[NoJitter, UniformJitter, NormalJitter, ExponentialJitter], Field(discriminator="kind")
]


# --------------------------------------------------------------------------- loss


class NoLoss(_StrictFrozen):
    """Every fragment arrives (collisions and overflow still apply)."""

    kind: Literal["none"] = "none"


class BernoulliLoss(_StrictFrozen):
    """Each fragment is lost independently with probability ``p``."""

    kind: Literal["bernoulli"] = "bernoulli"
    p: Probability


class GilbertElliottLoss(_StrictFrozen):
    """Two-state Markov (bursty) loss, one transition per fragment.

    Before each fragment the channel moves good -> bad with probability ``p`` and
    bad -> good with probability ``r``; in the good state a fragment is lost with
    probability ``loss_good``, in the bad state with ``loss_bad``. With the
    defaults (0 and 1, the Gilbert model) a loss burst lasts ``1/r`` fragments on
    average and the stationary loss rate is ``p / (p + r)``; in general it is
    ``(r * loss_good + p * loss_bad) / (p + r)``. The chain starts in the good state.
    """

    kind: Literal["gilbert_elliott"] = "gilbert_elliott"
    p: Probability
    r: Probability
    loss_good: Probability = 0.0
    loss_bad: Probability = 1.0

    @property
    def stationary_bad_probability(self) -> float:
        """Long-run fraction of fragments sent in the bad state."""
        total = self.p + self.r
        return 0.0 if total == 0 else self.p / total

    @property
    def stationary_loss_rate(self) -> float:
        """Long-run fraction of fragments lost."""
        bad = self.stationary_bad_probability
        return (1.0 - bad) * self.loss_good + bad * self.loss_bad


class RangeDependentLoss(_StrictFrozen):
    """Packet error rate as a logistic function of range.

    ``PER(d) = per_floor + (per_ceiling - per_floor) / (1 + exp(-(d - range_50_m) / width_m))``

    ``range_50_m`` is where PER is halfway between floor and ceiling, ``width_m``
    sets how sharp the edge of coverage is (PER goes from ~12 % to ~88 % of the
    span over ``range_50_m +- 2 width_m``). Range is evaluated at the time the
    message is offered, from the network's ``position_of``. Applied per fragment.
    """

    kind: Literal["range_dependent"] = "range_dependent"
    range_50_m: PositiveFinite
    width_m: PositiveFinite
    per_floor: Probability = 0.0
    per_ceiling: Probability = 1.0

    def packet_error_rate(self, range_m: float) -> float:
        """PER of one fragment at ``range_m`` metres."""
        z = (range_m - self.range_50_m) / self.width_m
        # exp overflow guard: the logistic saturates long before |z| = 700
        logistic = 1.0 / (1.0 + math.exp(-z)) if z > -700 else 0.0
        return self.per_floor + (self.per_ceiling - self.per_floor) * logistic


Loss = Annotated[
    Union[NoLoss, BernoulliLoss, GilbertElliottLoss, RangeDependentLoss],
    Field(discriminator="kind"),
]


# --------------------------------------------------------------------------- link


class LinkParams(_Frozen):
    """Parameters of one directed link (or of a shared medium).

    Attributes
    ----------
    bitrate_bps
        Channel bitrate, > 0; ``inf`` means zero serialization time.
    propagation_speed_mps
        Signal speed; acoustic ~1500, optical ~2.25e8; ``inf`` means zero propagation delay.
    latency_ms
        Fixed extra delay per message (modem processing), added after reception.
    jitter
        Random extra delay per message, added after reception.
    frame_overhead_bytes
        Bytes added on the wire to every fragment (preamble, modem header, FEC tail).
    mtu_bytes
        Largest fragment on the wire *including* ``frame_overhead_bytes``; ``None``
        is unlimited (one fragment per message). Must exceed the overhead.
    queue_limit_messages, queue_limit_bytes
        Transmit queue capacity (messages not yet completely transmitted, and their
        wire bytes including the new one); ``None`` is unlimited. A message that
        does not fit is dropped with cause ``queue_overflow``.
    queue_policy
        What a full or busy transmit queue does with a new message: ``drop_tail``
        (the default) drops the new one when the queue is full; ``replace`` first
        replaces a queued, not yet transmitted message of the same stream (same
        sender, destinations and kind) in its place, so the modem never spends
        air time on an outdated plan (the old one is dropped with cause ``replaced``).
    half_duplex
        The receiver cannot receive while it transmits (see ``turnaround_ms``).
    turnaround_ms
        After a half-duplex node stops transmitting it stays deaf this long.
    loss
        Fragment loss model.
    reorder
        If False (default, a single physical channel), deliveries on a link keep
        their offer order: jitter never lets a later message overtake an earlier
        one (needed also by MAVLink 2 signing, which rejects out-of-order
        timestamps as replays). If True, jitter is applied independently (netem style).
    source
        Where the figures come from (free text).
    """

    bitrate_bps: Annotated[float, Field(gt=0.0)]
    propagation_speed_mps: Annotated[float, Field(gt=0.0)] = math.inf
    latency_ms: NonNegativeFinite = 0.0
    jitter: Jitter = NoJitter()
    frame_overhead_bytes: Annotated[int, Field(ge=0)] = 0
    mtu_bytes: Annotated[int, Field(gt=0)] | None = None
    queue_limit_messages: Annotated[int, Field(gt=0)] | None = None
    queue_limit_bytes: Annotated[int, Field(gt=0)] | None = None
    queue_policy: Literal["drop_tail", "replace"] = "drop_tail"
    half_duplex: bool = False
    turnaround_ms: NonNegativeFinite = 0.0
    loss: Loss = NoLoss()
    reorder: bool = False
    source: str = ""

    @field_validator("bitrate_bps", "propagation_speed_mps")
    @classmethod
    def _not_nan(cls, value: float) -> float:
        if math.isnan(value):
            raise ValueError("must be a number > 0 (inf allowed)")
        return value

    @field_validator("mtu_bytes")
    @classmethod
    def _mtu_above_overhead(cls, value: int | None, info: Any) -> int | None:
        overhead = info.data.get("frame_overhead_bytes")
        if value is not None and overhead is not None and value <= overhead:
            raise ValueError(f"must be greater than frame_overhead_bytes ({overhead})")
        return value

    @property
    def fragment_capacity_bytes(self) -> int | None:
        """Payload bytes one fragment carries (``mtu - overhead``); ``None`` if unlimited.

        This is the size a codec must keep its frames within.
        """
        return None if self.mtu_bytes is None else self.mtu_bytes - self.frame_overhead_bytes


def parse_link_params(data: Mapping[str, Any] | LinkParams, path: str = "link") -> LinkParams:
    """Validate a mapping (e.g. from YAML) into :class:`LinkParams`.

    Parameters
    ----------
    data
        Field values; nested ``jitter`` and ``loss`` are mappings with a ``kind``.
    path
        Field-path prefix used in error messages.

    Returns
    -------
    LinkParams

    Raises
    ------
    links.errors.LinkConfigError
        Naming each invalid field as ``path.field``.
    """
    if isinstance(data, LinkParams):
        return data
    if not isinstance(data, Mapping):
        raise LinkConfigError(f"{path}: expected a mapping of link parameters, got {data!r}")
    try:
        return LinkParams.model_validate(dict(data))
    except ValidationError as error:
        raise LinkConfigError(format_validation_error(error, prefix=path)) from error

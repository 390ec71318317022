"""Named link presets with public figures, and overrides on top of them.

Each preset carries a ``source`` string that says which figures are from a
public datasheet or paper and which are this project's assumptions. Figures
marked *assumption* are placeholders of the right order of magnitude, chosen so
the preset behaves like its device class; override them when you have better
numbers (``resolve_link("acoustic_evologics_s2c_r", {"latency_ms": 120})``).

Presets are built by functions (no module-level mutable state); the models are
frozen, so handing the same instance out twice would also be safe.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from types import MappingProxyType
from typing import Any

from links.errors import LinkConfigError
from links.modem.model import LinkParams, parse_link_params

ACOUSTIC_SPEED_MPS = 1500.0
OPTICAL_SPEED_MPS = 2.25e8  # c / 1.33 (refractive index of sea water)
#: Messages a modem driver holds before it drops new ones (tail drop). An
#: assumption, not a datasheet figure: the negotiation offers 300 messages/s,
#: which no acoustic modem drains, and a real driver's queue is finite.
DRIVER_QUEUE_MESSAGES = 4


def _ideal() -> LinkParams:
    return LinkParams(
        bitrate_bps=math.inf,
        propagation_speed_mps=math.inf,
        source="Ideal channel: infinite bitrate, zero delay, no loss (reproduces Algorithm 1 of the paper).",
    )


def _optical_bluecomm200() -> LinkParams:
    return LinkParams(
        bitrate_bps=10e6,
        propagation_speed_mps=OPTICAL_SPEED_MPS,
        latency_ms=1.0,
        mtu_bytes=1500,
        frame_overhead_bytes=42,
        loss={"kind": "range_dependent", "range_50_m": 150.0, "width_m": 10.0},
        source=(
            "Sonardyne BlueComm 200 datasheet: up to 10 Mbit/s, range up to ~150 m, "
            "needs line of sight (modelled as a logistic PER edge at 150 m, width 10 m). "
            "Assumptions: 1 ms modem latency; Ethernet-like 1500-byte MTU with 42 bytes "
            "Ethernet+IPv4+UDP overhead; full duplex; light speed in water c/1.33."
        ),
    )


def _acoustic_evologics_s2c_r() -> LinkParams:
    return LinkParams(
        bitrate_bps=13_900.0,
        propagation_speed_mps=ACOUSTIC_SPEED_MPS,
        latency_ms=50.0,
        mtu_bytes=1024,
        frame_overhead_bytes=16,
        half_duplex=True,
        turnaround_ms=10.0,
        queue_limit_messages=DRIVER_QUEUE_MESSAGES,
        loss={"kind": "range_dependent", "range_50_m": 3500.0, "width_m": 200.0},
        source=(
            "EvoLogics S2C R 18/34 datasheet: up to 13.9 kbit/s, 3500 m range class "
            "(logistic PER edge at 3500 m, width 200 m), half-duplex, acoustic 1500 m/s. "
            "Assumptions (device-class figures, not from the datasheet): 50 ms modem "
            "processing latency, 1024-byte burst packets with 16 bytes framing each, "
            "10 ms transmit-to-receive turnaround, a driver queue of 4 messages."
        ),
    )


def _acoustic_whoi_micromodem() -> LinkParams:
    return LinkParams(
        bitrate_bps=5_400.0,
        propagation_speed_mps=ACOUSTIC_SPEED_MPS,
        latency_ms=500.0,
        mtu_bytes=256,
        frame_overhead_bytes=8,
        half_duplex=True,
        turnaround_ms=100.0,
        queue_limit_messages=DRIVER_QUEUE_MESSAGES,
        loss={"kind": "range_dependent", "range_50_m": 3000.0, "width_m": 300.0},
        source=(
            "WHOI Micro-Modem: PSK rates 80-5400 bit/s; default here is the fastest PSK "
            "rate, 5400 bit/s, with 256-byte frames (override bitrate_bps for slower "
            "rates, e.g. 80 for FSK). Half-duplex, acoustic 1500 m/s. Assumptions: "
            "500 ms per-packet latency (preamble/probe and decoding), 8 bytes framing per "
            "frame, 100 ms turnaround, logistic PER edge at 3000 m (width 300 m), "
            "a driver queue of 4 messages."
        ),
    )


def _acoustic_paper_60m() -> LinkParams:
    return LinkParams(
        bitrate_bps=0.5e6,
        propagation_speed_mps=ACOUSTIC_SPEED_MPS,
        queue_limit_messages=DRIVER_QUEUE_MESSAGES,
        source=(
            "Nielsen, Johansen, Blanke (ECC 2018), citing Stojanovic & Beaujean (2016): "
            "acoustic bandwidth up to 0.5 Mbit/s at 60 m. Acoustic 1500 m/s; no loss, "
            "no latency, full duplex, no MTU, so only bandwidth and propagation act "
            "(and a driver queue of 4 messages)."
        ),
    )


_PRESET_BUILDERS: Mapping[str, Callable[[], LinkParams]] = MappingProxyType({
    "ideal": _ideal,
    "optical_bluecomm200": _optical_bluecomm200,
    "acoustic_evologics_s2c_r": _acoustic_evologics_s2c_r,
    "acoustic_whoi_micromodem": _acoustic_whoi_micromodem,
    "acoustic_paper_60m": _acoustic_paper_60m,
})


def preset_names() -> tuple[str, ...]:
    """Names of the known presets, in a stable order."""
    return tuple(_PRESET_BUILDERS)


def get_preset(name: str, path: str = "link preset") -> LinkParams:
    """The parameters of preset ``name``.

    Parameters
    ----------
    name
        One of :func:`preset_names`.
    path
        Field path named in the error message.

    Returns
    -------
    LinkParams

    Raises
    ------
    links.errors.LinkConfigError
        For an unknown name; the message lists the known ones.
    """
    builder = _PRESET_BUILDERS.get(name)
    if builder is None:
        known = ", ".join(preset_names())
        raise LinkConfigError(f"{path}: unknown preset {name!r}; known presets: {known}")
    return builder()


def _merge(base: Mapping[str, Any], overrides: Mapping[str, Any]) -> dict[str, Any]:
    """Deep-merge ``overrides`` into ``base``; a nested model with a new ``kind`` is replaced."""
    merged = dict(base)
    for key, value in overrides.items():
        old = merged.get(key)
        if (
            isinstance(value, Mapping)
            and isinstance(old, Mapping)
            and value.get("kind", old.get("kind")) == old.get("kind")
        ):
            merged[key] = _merge(old, value)
        else:
            merged[key] = value
    return merged


def resolve_link(
    preset: str | LinkParams,
    overrides: Mapping[str, Any] | None = None,
    path: str = "network",
) -> LinkParams:
    """A preset (by name or value) with field overrides applied and validated.

    Parameters
    ----------
    preset
        A preset name or a :class:`LinkParams`.
    overrides
        Field values to replace, e.g. ``{"bitrate_bps": 9200, "loss": {"kind":
        "bernoulli", "p": 0.1}}``. A nested ``jitter``/``loss`` mapping with the
        same ``kind`` (or none) updates only the given fields; with another
        ``kind`` it replaces the model.
    path
        Field-path prefix for error messages.

    Returns
    -------
    LinkParams

    Raises
    ------
    links.errors.LinkConfigError
        Unknown preset, or an override that makes the link invalid (the message
        names ``path.field``).
    """
    base = get_preset(preset, f"{path}.preset") if isinstance(preset, str) else preset
    if not overrides:
        return base
    if not isinstance(overrides, Mapping):
        raise LinkConfigError(f"{path}: overrides must be a mapping, got {overrides!r}")
    merged = _merge(base.model_dump(), overrides)
    if "source" not in overrides and base.source:
        changed = ", ".join(sorted(overrides))
        merged["source"] = f"{base.source} Overridden: {changed}."
    return parse_link_params(merged, path)

"""Link parameter models and presets: validation, error messages, overrides."""

from __future__ import annotations

import math

import pytest

from links.errors import LinkConfigError
from links.modem.model import (
    GilbertElliottLoss,
    LinkParams,
    RangeDependentLoss,
    parse_link_params,
)
from links.modem.presets import get_preset, preset_names, resolve_link


def test_every_preset_is_valid_and_documents_its_source():
    assert set(preset_names()) == {
        "ideal",
        "optical_bluecomm200",
        "acoustic_evologics_s2c_r",
        "acoustic_whoi_micromodem",
        "acoustic_paper_60m",
    }
    for name in preset_names():
        params = get_preset(name)
        assert isinstance(params, LinkParams)
        assert len(params.source) > 20, name


def test_preset_figures_match_the_design_table():
    assert math.isinf(get_preset("ideal").bitrate_bps)
    assert math.isinf(get_preset("ideal").propagation_speed_mps)
    assert get_preset("optical_bluecomm200").bitrate_bps == 10e6
    assert get_preset("optical_bluecomm200").propagation_speed_mps == pytest.approx(2.25e8)
    evologics = get_preset("acoustic_evologics_s2c_r")
    assert evologics.bitrate_bps == 13_900 and evologics.half_duplex
    assert evologics.propagation_speed_mps == 1500
    assert 80 <= get_preset("acoustic_whoi_micromodem").bitrate_bps <= 5400
    assert get_preset("acoustic_paper_60m").bitrate_bps == 0.5e6


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(LinkConfigError) as error:
        get_preset("acoustic_nonexistent")
    for name in preset_names():
        assert name in str(error.value)


def test_overrides_apply_on_top_of_a_preset_and_keep_the_rest():
    params = resolve_link("acoustic_evologics_s2c_r", {"bitrate_bps": 9200, "loss": {"range_50_m": 1000}})
    assert params.bitrate_bps == 9200
    assert isinstance(params.loss, RangeDependentLoss)
    assert params.loss.range_50_m == 1000 and params.loss.width_m == 200
    assert params.half_duplex
    assert "Overridden" in params.source
    replaced = resolve_link("ideal", {"loss": {"kind": "bernoulli", "p": 0.25}})
    assert replaced.loss.kind == "bernoulli" and replaced.loss.p == 0.25


@pytest.mark.parametrize(
    ("overrides", "field", "fragment"),
    [
        ({"bitrate_bps": -5}, "network.bitrate_bps", "-5"),
        ({"bitrate_bps": 0}, "network.bitrate_bps", "greater than 0"),
        ({"bitrate_bps": float("nan")}, "network.bitrate_bps", "nan"),
        ({"loss": {"kind": "bernoulli", "p": 1.5}}, "network.loss.bernoulli.p", "1.5"),
        ({"loss": {"kind": "bernoulli", "p": -0.1}}, "network.loss.bernoulli.p", "-0.1"),
        ({"loss": {"kind": "gilbert_elliott", "p": 0.1, "r": 2}}, "network.loss.gilbert_elliott.r", "2"),
        ({"mtu_bytes": 16, "frame_overhead_bytes": 16}, "network.mtu_bytes", "frame_overhead_bytes"),
        ({"mtu_bytes": 8, "frame_overhead_bytes": 16}, "network.mtu_bytes", "8"),
        ({"latency_ms": -1}, "network.latency_ms", "-1"),
        ({"jitter": {"kind": "normal", "sigma_ms": -2}}, "network.jitter.normal.sigma_ms", "-2"),
        ({"queue_limit_messages": 0}, "network.queue_limit_messages", "0"),
        ({"bitrat_bps": 5}, "network.bitrat_bps", "Extra"),
    ],
)
def test_bad_input_is_a_config_error_naming_the_field(overrides, field, fragment):
    with pytest.raises(LinkConfigError) as error:
        resolve_link("ideal", overrides)
    message = str(error.value)
    assert message.startswith(field + ":"), message
    assert fragment in message


def test_parse_link_params_uses_the_given_path_and_accepts_inf():
    params = parse_link_params({"bitrate_bps": "inf", "propagation_speed_mps": math.inf}, "links.0->1")
    assert math.isinf(params.bitrate_bps)
    with pytest.raises(LinkConfigError, match=r"^links\.0->1\.bitrate_bps:"):
        parse_link_params({"bitrate_bps": -1}, "links.0->1")
    with pytest.raises(LinkConfigError, match="expected a mapping"):
        parse_link_params(42, "links.0->1")


def test_fragment_capacity_is_mtu_minus_overhead():
    params = parse_link_params({"bitrate_bps": 1000, "mtu_bytes": 64, "frame_overhead_bytes": 8})
    assert params.fragment_capacity_bytes == 56
    assert parse_link_params({"bitrate_bps": 1000}).fragment_capacity_bytes is None


def test_gilbert_elliott_stationary_figures():
    model = GilbertElliottLoss(p=0.05, r=0.25)
    assert model.stationary_bad_probability == pytest.approx(0.05 / 0.30)
    assert model.stationary_loss_rate == pytest.approx(0.05 / 0.30)
    partial = GilbertElliottLoss(p=0.1, r=0.4, loss_good=0.01, loss_bad=0.5)
    assert partial.stationary_loss_rate == pytest.approx(0.8 * 0.01 + 0.2 * 0.5)


def test_range_dependent_per_is_a_logistic_edge():
    model = RangeDependentLoss(range_50_m=100, width_m=10)
    assert model.packet_error_rate(100) == pytest.approx(0.5)
    assert model.packet_error_rate(0) < 1e-4
    assert model.packet_error_rate(200) > 1 - 1e-4
    assert model.packet_error_rate(-1e9) == 0.0
    assert model.packet_error_rate(1e9) == 1.0

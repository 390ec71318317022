"""Configuration of the thruster command path and the HIL runtime (scenario key ``actuation``)."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict


class ActuationConfig(BaseModel):
    """How the controller's tau reaches the plant.

    ``direct``: tau goes straight to the Vehicle3DOF inputs.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    mode: Literal["direct"] = "direct"

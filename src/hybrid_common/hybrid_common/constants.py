"""Physical and project-wide constants (one home for each)."""

from __future__ import annotations

#: Standard gravity (m/s^2 per g).
G_STD: float = 9.80665

#: Kanai-Tajimi ground motion ``(omega_g rad/s, zeta_g, intensity)`` of a model without a ``ground_filter``: the
#: simulator's synthetic ground motion and the shape of the design ground motion the controller's plausibility
#: limits are derived for.
KANAI_TAJIMI_DEFAULTS: tuple[float, float, float] = (15.6, 0.6, 1.0)

#: Default sample rate of the plant and the controller (Hz) when a config or parameter gives none (or 0).
DEFAULT_SAMPLE_RATE_HZ: float = 500.0

#: Default discretisation of the continuous controller (the controller node's ``discretisation`` parameter; the
#: design tool's margins are computed for it).
DEFAULT_DISCRETISATION: str = "zoh"

#: Default UDP ports of the testbed bridge <-> DAQ link on loopback: the DAQ sends sensor frames to
#: ``DEFAULT_BRIDGE_PORT`` (the bridge listens there) and the bridge sends actuator frames to
#: ``DEFAULT_DAQ_PORT`` (the DAQ listens there).
DEFAULT_BRIDGE_PORT: int = 50000
DEFAULT_DAQ_PORT: int = 50001

#: The built-in model used when a node or program is given none.
DEFAULT_MODEL: str = "lu-skelton-5story"

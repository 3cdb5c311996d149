"""The closed loop one run simulates: plant, observer, controller, set point and disturbance.

Its own module so that the engines (:mod:`.simulation`, :mod:`.affine_rk4`, :mod:`.batch`) all
import it and none imports another for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .controllers import Controller
from .errors import ConfigurationError
from .observer import ExtendedStateObserver
from .plant import LinearPlant
from .profiles import Constant, Profile


@dataclass
class ClosedLoop:
    """Everything one run needs.

    Parameters
    ----------
    plant, observer, controller
        The true plant, the extended state observer and the controller reading it.
    setpoint, disturbance
        r(t) and the external disturbance w(t).
    x0
        Plant initial state.
    x_hat0
        Observer start: ``None``/``"zero"``, ``"output"`` (C x-hat(0) = y(0)) or a vector
        (disturbance states start at zero).
    """

    plant: LinearPlant
    observer: ExtendedStateObserver
    controller: Controller
    setpoint: Profile = field(default_factory=Constant)
    disturbance: Profile = field(default_factory=Constant)
    x0: np.ndarray | None = None
    x_hat0: np.ndarray | str | None = None

    def initial_states(self) -> tuple[np.ndarray, np.ndarray]:
        """x(0) and the observer's z(0)."""
        n = self.plant.n
        x0 = np.zeros(n) if self.x0 is None else np.asarray(self.x0, dtype=float).reshape(n)
        if not np.all(np.isfinite(x0)):
            raise ConfigurationError("initial_state: contains non-finite entries")
        return x0, self.observer.initial_state(self.x_hat0, self.plant.output(x0))

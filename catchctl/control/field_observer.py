"""Estimate of the deformation field below the contact face, for the inner loop.

Only the contact face is measured; the backstepping law needs ``φ_e`` on every depth node
(model.md §4). The estimate is a copy of the PDE with the identified θ̂, driven by the
measured fingertip depth: where the rigid tip touches it imposes the face (a Dirichlet
input, as on the sample), elsewhere the copy's face is free. With θ̂ = θ the copy's error
decays at the sample's own rate; with θ̂ ≠ θ it is biased, and the outer admittance loop
acts on the measured force. It steps once per sensor frame. Pure numerics.
"""

from __future__ import annotations

import numpy as np

from catchctl.model.grid import Grid
from catchctl.model.material import Theta
from catchctl.model.plant import ViscoelasticPlant
from catchctl.model.templates import Template

__all__ = ["FieldObserver"]


class FieldObserver:
    """PDE-copy observer of φ driven by the measured fingertip depth.

    Parameters
    ----------
    grid : Grid
        The controller's model grid.
    theta : Theta
        Identified θ̂.
    template : Template
        The fingertip's shape.
    frame_period_s : float
        Sensor frame period (the observer's step), s.
    contact_layer_mm : float or None
        The sample's contact layer (the plant's reading, docs/model.md §1).
    """

    def __init__(
        self,
        grid: Grid,
        theta: Theta,
        template: Template,
        frame_period_s: float,
        contact_layer_mm: float | None = None,
    ):
        self._copy = ViscoelasticPlant(
            grid, theta, dt=frame_period_s, scheme="bdf2", contact_layer_mm=contact_layer_mm
        )
        self.template = template
        self.frame_period_s = float(frame_period_s)
        self._last_t: float | None = None

    def reset(self) -> None:
        """Back to rest."""
        self._copy.reset()
        self._last_t = None

    def update(self, t: float, ee_depth_mm: float) -> None:
        """Take the frame at station time ``t`` with the measured depth ``ee_depth_mm``.

        Missed frames are bridged by extra steps at the same depth.
        """
        steps = 1
        if self._last_t is not None:
            steps = max(1, round((t - self._last_t) / self.frame_period_s))
        for _ in range(steps):
            self._copy.step_indent(float(ee_depth_mm), self.template)
        self._last_t = t

    @property
    def phi(self) -> np.ndarray:
        """Estimated field φ̂, ``grid.shape``, mm."""
        return self._copy.phi

    def depth_sum(self, weights: np.ndarray) -> np.ndarray:
        """``Σ_i weights_i φ̂(x_i, ·)``, ``(ny, nz)``: a depth quadrature of the estimate.

        The same as ``weights @ phi`` over the depth axis, without rebuilding the field
        (the inner loop's kernel integral, paper eq. 3dpdeerror2, needs only this).
        """
        return self._copy.depth_sum(weights)

    @property
    def resultant_force(self) -> float:
        """The copy's predicted resultant force, N."""
        return self._copy.resultant_force()

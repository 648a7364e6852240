"""Identification of θ = (ε, a1, a2, λ): the paper's adaptive observer and its reference.

Paper section "Observer-Based Parameter Identification"; design note ``model.md`` §3;
user documentation ``docs/calibration.md``. Pure numerics: no I/O, no clock.

- :mod:`~catchctl.identification.filters` — the regressor filter ``1/(s + L′)``,
  discretised exactly for piecewise-linear (first-order-hold) samples;
- :mod:`~catchctl.identification.regressor` — the rows ``Ψ = [Δφ, f, f_t, φ]`` of the
  full-field channel, with the force from the field or from the taxels;
- :mod:`~catchctl.identification.observer` — the adaptive observer (paper eqs.
  regressor1, Psi, theta) on stacked rows of current and replayed runs;
- :mod:`~catchctl.identification.batch` — batch least squares on the same stacked data,
  with a covariance that holds for correlated rows;
- :mod:`~catchctl.identification.persistence` — persistent excitation as numbers and the
  name of the unexcited direction;
- :mod:`~catchctl.identification.excitation` — force programs inside a material's range;
- :mod:`~catchctl.identification.face_only` — output-error identification from the
  contact face alone (taxel forces and displacements);
- :mod:`~catchctl.identification.fingertip_inverse` — a fingertip preset's skin creep
  and crosstalk, inverted on the recorded taxel forces before identification.

What calibrate runs on them:

- :mod:`~catchctl.identification.run_data` — one run's frames and what it was;
- :mod:`~catchctl.identification.orchestrate` — ``identify``: check the stacked runs,
  undo the fingertip, choose the estimator of the channel and reading;
- :mod:`~catchctl.identification.full_field` — the full field, face-traction reading
  (observer and batch LS); :mod:`~catchctl.identification.full_field_layer` — the full
  field, contact-layer reading (layer_fit.py); :mod:`~catchctl.identification.contact_face`
  — the contact face alone (face_only.py);
- :mod:`~catchctl.identification.field_noise` — the full field's declared noise and its
  share of the rows;
- :mod:`~catchctl.identification.result` — what an estimator found;
  :mod:`~catchctl.identification.verdict` — whether it is trustworthy.
"""

__all__: list[str] = []

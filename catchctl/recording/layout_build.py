"""The Foxglove layout shipped with catchctl, built with the SDK's layout classes.

``catchctl layout --out FILE`` writes the packaged file
``catchctl/recording/layouts/catchctl.json``; this module is where it comes from:
``python -m catchctl.recording.layout_build`` rewrites it after a change here. The
layout uses the log's topics only (:data:`catchctl.recording.schemas.TOPICS`), so it
opens a recorded run (``run.mcap``, ``calibration.mcap``) and a live one
(``--live``) alike. Panels:

- force against its target: the measured resultant, the plant's true one (simulation),
  the reference's target, and the force error;
- depth: the fingertip's, the commanded and the reference depth;
- CDE's contact: the reference contact area against the true one (simulation) and the
  area error, and the face RMS error (the deformation index's terms, ``docs/logs.md``);
- the taxel map: ``/catchctl/sensor/taxels`` as a point cloud coloured by force;
- θ̂: ε, a1, a2, λ with their 95 % intervals (±1.96 σ from the covariance a calibrate
  log carries on its last estimate), computed by a user script of the layout;
- safety events, as raw messages.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import foxglove.layouts as fl

from catchctl.recording import schemas

__all__ = ["LAYOUT_RESOURCE", "THETA_SCRIPT_OUTPUT", "build_layout", "layout_path"]

LAYOUT_RESOURCE = "layouts/catchctl.json"
"""The packaged layout, relative to :mod:`catchctl.recording`."""
THETA_SCRIPT_OUTPUT = "/foxglove_script/catchctl/theta_interval"
"""The θ̂ interval script's output topic (visible inside Foxglove only)."""

_THETA = ("epsilon", "a1", "a2", "lam")

# TypeScript run by Foxglove: the covariance is row-major 4×4 (docs/logs.md), so σ_i is
# the square root of element 5·i; an estimate without covariance has no interval
_THETA_SCRIPT = """\
// catchctl: θ̂ with its 95 % interval (±1.96 σ from /catchctl/theta's covariance).
import { Input } from "./types";

type Output = {
  epsilon: number; epsilon_lo: number; epsilon_hi: number;
  a1: number; a1_lo: number; a1_hi: number;
  a2: number; a2_lo: number; a2_hi: number;
  lam: number; lam_lo: number; lam_hi: number;
};

export const inputs = ["/catchctl/theta"];
export const output = "OUTPUT_TOPIC";

export default function script(event: Input<"/catchctl/theta">): Output {
  const m = event.message;
  const cov = Array.from(m.covariance ?? []);
  const half = (i: number) => (cov.length === 16 ? 1.96 * Math.sqrt(cov[5 * i]) : NaN);
  return {
    epsilon: m.epsilon, epsilon_lo: m.epsilon - half(0), epsilon_hi: m.epsilon + half(0),
    a1: m.a1, a1_lo: m.a1 - half(1), a1_hi: m.a1 + half(1),
    a2: m.a2, a2_lo: m.a2 - half(2), a2_hi: m.a2 + half(2),
    lam: m.lam, lam_lo: m.lam - half(3), lam_hi: m.lam + half(3),
  };
}
""".replace("OUTPUT_TOPIC", THETA_SCRIPT_OUTPUT)


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(
        title=title,
        config=fl.PlotConfig(
            paths=[
                fl.PlotSeries(value=path, label=label, timestamp_method="receiveTime")
                for path, label in series
            ],
            show_legend=True,
            legend_display="floating",
            is_synced=True,
            x_axis_val="timestamp",
        ),
    )


def _theta_plot() -> fl.PlotPanel:
    series = []
    for name in _THETA:
        series.append((f"{schemas.TOPIC_THETA}.{name}", f"θ̂ {name}"))
        series.append((f"{THETA_SCRIPT_OUTPUT}.{name}_lo", f"{name} 95 % low"))
        series.append((f"{THETA_SCRIPT_OUTPUT}.{name}_hi", f"{name} 95 % high"))
    return _plot("θ̂ with 95 % intervals", series)


def _taxel_map() -> fl.ThreeDeePanel:
    return fl.ThreeDeePanel(
        title="Taxel map (force, N; lengths in mm shown as m)",
        config=fl.ThreeDeeConfig(
            follow_tf=schemas.FRAME_ID,
            topics={
                schemas.TOPIC_TAXELS: fl.BaseRendererPointCloudTopicSettings(
                    visible=True,
                    color_mode="colormap",
                    color_map="turbo",
                    color_field="force",
                    point_size=8.0,
                )
            },
        ),
    )


def build_layout() -> str:
    """The layout as JSON text (the SDK's layout format, ``version`` 1)."""

    def split(direction: str, *panels: fl.BasePanel | fl.SplitContainer) -> fl.SplitContainer:
        return fl.SplitContainer(
            direction=direction, items=[fl.SplitItem(content=p) for p in panels]
        )

    force = _plot(
        "Force vs target (N)",
        [
            (f"{schemas.TOPIC_WRENCH}.wrench.force.x", "measured"),
            (f"{schemas.TOPIC_TRUE_WRENCH}.wrench.force.x", "true (simulation)"),
            (f"{schemas.TOPIC_REFERENCE}.target_force", "target"),
            (f"{schemas.TOPIC_ERROR}.force_error", "error"),
        ],
    )
    depth = _plot(
        "Depth (mm)",
        [
            (f"{schemas.TOPIC_FRAME}.ee_depth", "fingertip"),
            (f"{schemas.TOPIC_CONTROLLER}.commanded_depth", "commanded"),
            (f"{schemas.TOPIC_REFERENCE}.reference_depth", "reference"),
        ],
    )
    contact = _plot(
        "CDE: contact area (mm²) and face error (mm)",
        [
            (f"{schemas.TOPIC_REFERENCE}.reference_area", "reference area"),
            (f"{schemas.TOPIC_TRUE_CONTACT}.contact_area", "true area (simulation)"),
            (f"{schemas.TOPIC_ERROR}.area_error", "area error"),
            (f"{schemas.TOPIC_ERROR}.face_rms_error", "face RMS error"),
        ],
    )
    safety = fl.RawMessagesPanel(
        title="Safety events", config=fl.RawMessagesConfig(topic_path=schemas.TOPIC_SAFETY)
    )
    layout = fl.Layout(
        content=split(
            "row",
            split("column", force, depth, contact),
            split("column", _taxel_map(), _theta_plot(), safety),
        ),
        user_scripts={
            "catchctl-theta-interval": fl.UserScript(
                name="catchctl θ̂ interval", source_code=_THETA_SCRIPT
            )
        },
    )
    return layout.to_json()


def layout_path() -> Path:
    """The packaged layout file."""
    return Path(str(files("catchctl.recording").joinpath(LAYOUT_RESOURCE)))


if __name__ == "__main__":  # pragma: no cover - regenerates the packaged file
    layout_path().write_text(build_layout() + "\n", encoding="utf-8")

"""The Foxglove layout of the HEXO graph (config/foxglove/hexo.json), built with foxglove.layouts.

    python -m hexo_motion.foxglove.layout [--out config/foxglove/hexo.json] [--check]

Tabs (every path is a Foxglove message path into our bags' ros2msg schemas; test/foxglove checks
each against the schemas of a demo-like bag):
  Joints      per joint (left/right hip/knee): measured /hexo/joint_states.position, the generator's
              reference /hexo/reference.position, the +-2 sigma band of the ProMP (a user script
              adds position -+ 2 position_sigma, output topic BAND_TOPIC), and what the bridge put
              on the bus /hexo/command_sent.position
  Gait        gait phase per leg (/hexo/gait_phase{leg=="left"}.phase ...), stance, heel strikes
              and toe-offs (/hexo/gait_events), per-update R before/after (/hexo/adaptation)
  Safety      /hexo/status: SAFE STOP indicator with its reason, mode, the bridge's diagnostics
              (/diagnostics: rejects per reason, interlock trips), the raw status message

Joint indices: the bridge publishes /hexo/joint_states and /hexo/command_sent in the mapping's
order (config/can_mapping.yaml `joints`), the generator /hexo/reference in the model's order; both
are JOINTS below (the test asserts it against the mapping and a learned model's order).
The x axis is the receive time (the bag's log time: simulated time in the demo's bags).
"""
from __future__ import annotations

import argparse
import json
import pathlib
import sys

from hexo_common.joints import LEGS
from hexo_common.topics import DIAGNOSTICS

JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
BAND_SIGMAS = 2.0
BAND_TOPIC = "/foxglove_script/hexo_reference_band"
COLORS = {"measured": "#1f77b4", "reference": "#d62728", "band": "#ff9896", "sent": "#2ca02c"}

BAND_SCRIPT = f"""\
// +-{BAND_SIGMAS:g} sigma band of the ProMP reference, per joint (same order as /hexo/reference.joint_names).
import {{ Input }} from "./types";

export const inputs = ["/hexo/reference"];
export const output = "{BAND_TOPIC}";

type Output = {{ joint_names: string[]; lower: number[]; upper: number[] }};

export default function script(event: Input<"/hexo/reference">): Output {{
  const m = event.message;
  const position = Array.from(m.position as ArrayLike<number>);
  const sigma = Array.from((m.position_sigma ?? []) as ArrayLike<number>);
  const k = {BAND_SIGMAS:g};
  return {{
    joint_names: Array.from(m.joint_names),
    lower: position.map((p, i) => p - k * (sigma[i] ?? 0)),
    upper: position.map((p, i) => p + k * (sigma[i] ?? 0)),
  }};
}}
"""


def _joint_plot(fl, index: int, joint: str):
    series = [
        fl.PlotSeries(value=f"/hexo/joint_states.position[{index}]", label=f"{joint} measured",
                      color=COLORS["measured"]),
        fl.PlotSeries(value=f"/hexo/reference.position[{index}]", label=f"{joint} reference",
                      color=COLORS["reference"]),
        fl.PlotSeries(value=f"{BAND_TOPIC}.lower[{index}]", label=f"-{BAND_SIGMAS:g} sigma",
                      color=COLORS["band"], line_style="dashed"),
        fl.PlotSeries(value=f"{BAND_TOPIC}.upper[{index}]", label=f"+{BAND_SIGMAS:g} sigma",
                      color=COLORS["band"], line_style="dashed"),
        fl.PlotSeries(value=f"/hexo/command_sent.position[{index}]", label=f"{joint} sent (bridge)",
                      color=COLORS["sent"], line_style="dotted"),
    ]
    return fl.PlotPanel(title=f"{joint} (rad)", config=fl.PlotConfig(
        paths=series, show_legend=True, legend_display="top", y_axis_label="rad", following_view_width=6.0))


def _grid(fl, panels, columns: int):
    rows = [panels[i:i + columns] for i in range(0, len(panels), columns)]
    return fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=fl.SplitContainer(direction="row", items=[fl.SplitItem(content=p) for p in row]))
        for row in rows])


def build_layout():
    """The layout object (foxglove.layouts.Layout)."""
    import foxglove.layouts as fl

    joints = _grid(fl, [_joint_plot(fl, i, j) for i, j in enumerate(JOINTS)], 2)

    phase = fl.PlotPanel(title="gait phase z per leg", config=fl.PlotConfig(paths=[
        fl.PlotSeries(value=f'/hexo/gait_phase{{leg=="{leg}"}}.phase', label=f"{leg} phase") for leg in LEGS
    ], show_legend=True, legend_display="top", min_y_value=0.0, max_y_value=1.0, following_view_width=6.0))
    stance = fl.StateTransitionsPanel(title="stance and heel strikes", config=fl.StateTransitionsConfig(paths=[
        *[fl.StateTransitionsSeries(value=f'/hexo/gait_phase{{leg=="{leg}"}}.in_stance', label=f"{leg} in stance")
          for leg in LEGS],
        *[fl.StateTransitionsSeries(value=f'/hexo/gait_events{{leg=="{leg}"}}.type', label=f"{leg} event (0 heel strike, 1 toe-off)")
          for leg in LEGS],
        *[fl.StateTransitionsSeries(value=f'/hexo/gait_phase{{leg=="{leg}"}}.valid', label=f"{leg} phase valid")
          for leg in LEGS],
    ]))
    cost = fl.PlotPanel(title="R per update (rad): before / after", config=fl.PlotConfig(paths=[
        s for leg in LEGS for s in (
            fl.PlotSeries(value=f'/hexo/adaptation{{leg=="{leg}"}}.total_cost_before', label=f"{leg} R before",
                          line_style="dashed"),
            fl.PlotSeries(value=f'/hexo/adaptation{{leg=="{leg}"}}.total_cost_after', label=f"{leg} R after"))
    ], show_legend=True, legend_display="top"))
    gait = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=phase), fl.SplitItem(content=stance), fl.SplitItem(content=cost)])

    indicator = fl.IndicatorPanel(title="safety state", config=fl.IndicatorConfig(
        path="/hexo/status.safe_stop_active", style="background", font_size=48,
        rules=[fl.IndicatorRule(raw_value="true", operator="=", color="#d62728", label="SAFE STOP")],
        fallback_color="#2ca02c", fallback_label="commanding"))
    states = fl.StateTransitionsPanel(title="safe stop reason, exoskeleton mode", config=fl.StateTransitionsConfig(paths=[
        fl.StateTransitionsSeries(value="/hexo/status.safe_stop_active", label="safe stop"),
        fl.StateTransitionsSeries(value="/hexo/status.safe_stop_reason", label="reason"),
        fl.StateTransitionsSeries(value="/hexo/status.mode_name", label="exoskeleton mode"),
        fl.StateTransitionsSeries(value="/hexo/command_sent.mode", label="command mode (0 track, 1 hold, 2 limited)"),
        fl.StateTransitionsSeries(value="/hexo/reference.status", label="reference status (0 ok, 1 hold, 2 limited)"),
    ]))
    status = fl.RawMessagesPanel(title="/hexo/status", config=fl.RawMessagesConfig(topic_path="/hexo/status"))
    diag = fl.DiagnosticsSummaryPanel(title="diagnostics", config=fl.DiagnosticsSummaryConfig(
        topic_to_render=DIAGNOSTICS, sort_by_level=True))
    detail = fl.DiagnosticsDetailPanel(title="diagnostics detail (rejects per reason, trips)",
                                       config=fl.DiagnosticsDetailConfig(topic_to_render=DIAGNOSTICS))
    safety = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(proportion=1, content=indicator), fl.SplitItem(proportion=2, content=states),
            fl.SplitItem(proportion=2, content=status)])),
        fl.SplitItem(proportion=1, content=fl.SplitContainer(direction="column", items=[
            fl.SplitItem(content=diag), fl.SplitItem(content=detail)])),
    ])

    return fl.Layout(
        content=fl.TabContainer(tabs=[
            fl.TabItem(title="Joints", content=joints),
            fl.TabItem(title="Gait", content=gait),
            fl.TabItem(title="Safety", content=safety),
        ]),
        user_scripts={"hexo_reference_band": fl.UserScript(name="HEXO reference +-2 sigma band", source_code=BAND_SCRIPT)},
    )


def layout_json() -> str:
    """The layout as the committed file's text (sorted keys, 2-space indent, trailing newline)."""
    return json.dumps(json.loads(build_layout().to_json()), indent=2, sort_keys=True) + "\n"


def default_path() -> pathlib.Path:
    return pathlib.Path(__file__).resolve().parents[4] / "config" / "foxglove" / "hexo.json"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hexo_motion.foxglove.layout", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(default_path()), help="where to write the layout JSON")
    ap.add_argument("--check", action="store_true", help="exit 1 when the file differs from the generated layout")
    args = ap.parse_args(argv)
    text = layout_json()
    out = pathlib.Path(args.out)
    if args.check:
        same = out.is_file() and out.read_text() == text
        print(f"{out}: {'up to date' if same else 'differs from the generated layout'}")
        return 0 if same else 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

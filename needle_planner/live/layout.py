"""The Foxglove layout of the bridge (config/foxglove/needle.json), built with foxglove-sdk's
own layout types, so that what the file names is what the bridge serves:

    python -m needle_planner.live.layout > config/foxglove/needle.json

Left, the 3D scene (frame `world`, /needle/scene); right, from the top: the commanded and
measured force, twist and depth, the deviation from the plan and the planning time per plan;
the driver's state over time; the log; buttons for start, pause, resume, stop and emergency
stop; a Publish panel with a console request to edit; the calibration and version parameters.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from needle_planner.live.console import EXAMPLE, TOPIC

# The bridge's channels (ros/foxglove_bridge.py serves them under these names) and the driver
# services it offers, by their Foxglove button.
SCENE = "/needle/scene"
COMMAND = "/needle/command"
STATUS = "/needle/status"
DEVIATION = "/needle/deviation"
PLAN_INFO = "/needle/plan"
LOG = "/needle/log"
SERVICES = (("start", "Start", "#2e7d32"), ("pause", "Pause", "#f9a825"),
            ("resume", "Resume", "#1565c0"), ("stop", "Stop", "#616161"),
            ("emergency_stop", "EMERGENCY STOP", "#c62828"))


def _plot(title: str, *series: tuple[str, str]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=path, label=label) for path, label in series],
        show_legend=True))


def layout() -> fl.Layout:
    scene = fl.ThreeDeePanel(title="Needle", config=fl.ThreeDeeConfig(
        follow_tf="world", fixed_frame="world",
        topics={SCENE: fl.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_plot("Tendon force (N)",
                                   (f"{COMMAND}.force", "commanded"),
                                   (f"{STATUS}.measured_force", "measured"))),
        fl.SplitItem(content=_plot("Twist (rad)", (f"{COMMAND}.twist", "commanded"),
                                   (f"{STATUS}.measured_twist", "measured"))),
        fl.SplitItem(content=_plot("Depth (m)", (f"{COMMAND}.depth", "commanded"),
                                   (f"{STATUS}.measured_depth", "measured"))),
        fl.SplitItem(content=_plot("Deviation from the plan",
                                   (f"{DEVIATION}.position", "position (m)"),
                                   (f"{DEVIATION}.heading", "heading (rad)"))),
        fl.SplitItem(content=_plot("Planning time (s)",
                                   (f"{PLAN_INFO}.planning_time_s", "per plan"))),
    ])
    state = fl.StateTransitionsPanel(title="Driver state", config=fl.StateTransitionsConfig(
        paths=[fl.StateTransitionsSeries(value=f"{STATUS}.state_name", label="driver")]))
    buttons = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=fl.ServiceCallPanel(title=label, config=fl.ServiceCallConfig(
            service_name=f"/driver/{name}", request_payload="{}", button_text=label,
            button_color=colour, timeout_seconds=5.0)))
        for name, label, colour in SERVICES])
    console = fl.SplitContainer(direction="row", items=[
        fl.SplitItem(content=fl.PublishPanel(title="Request", config=fl.PublishConfig(
            topic_name=TOPIC, datatype="needle.ConsoleRequest", button_text="Send request",
            advanced_view=True, value=json.dumps(EXAMPLE, indent=2)))),
        fl.SplitItem(content=fl.ParametersPanel(title="Calibration and software")),
    ])
    right = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(proportion=4, content=plots),
        fl.SplitItem(proportion=1, content=state),
        fl.SplitItem(proportion=2, content=fl.LogPanel(title="Log", config=fl.LogConfig(
            topic_to_render=LOG))),
        fl.SplitItem(proportion=1, content=buttons),
        fl.SplitItem(proportion=2, content=console),
    ])
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)]))


def layout_json() -> str:
    """The layout as the shipped file holds it (indented, a newline at the end)."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")

"""configs/foxglove-layout.json: a Foxglove layout (the app's "Import from file...") for what --live serves.

The format is the one Foxglove exports and imports (``configById`` keyed "PanelType!id",
a binary ``layout`` tree of splits, ``globalVariables``, ``userNodes``,
``playbackConfig``), as in Lichtblick's and Foxglove Studio's default layouts; the panel
settings are the Plot, State Transitions and Raw Messages keys of Foxglove's layout
schema (foxglove-sdk's ``foxglove.layouts``). Every message path must name a topic the
live view serves and a field of its schema.
"""

from __future__ import annotations

import json
from pathlib import Path

from rig.control.ticklog import TICK_FIELDS, TICK_TOPIC
from rig.live.feeds import SIM_STATE_FIELDS, SIM_STATE_TOPIC
from rig.logio.session import LINK_FIELDS, LINK_TOPIC, TELEMETRY_FIELDS, TELEMETRY_TOPIC
from rig.logio.writer import EVENT_FIELDS, EVENTS_TOPIC

LAYOUT = Path(__file__).resolve().parents[2] / "configs" / "foxglove-layout.json"
SERVED = {
    TELEMETRY_TOPIC: {f.name for f in TELEMETRY_FIELDS},
    LINK_TOPIC: {f.name for f in LINK_FIELDS},
    EVENTS_TOPIC: {f.name for f in EVENT_FIELDS},
    TICK_TOPIC: set(TICK_FIELDS),
    SIM_STATE_TOPIC: {f.name for f in SIM_STATE_FIELDS},
}
PLOT_KEYS = {
    "paths", "minXValue", "maxXValue", "minYValue", "maxYValue", "showLegend", "legendDisplay", "floatingLegendPosition",
    "showPlotValuesInLegend", "showXAxisLabels", "showYAxisLabels", "isSynced", "xAxisVal", "timeRange", "xAxisPath",
    "xAxisLabel", "timeWindowMode", "playbackBarPosition", "yAxisLabel", "followingViewWidth", "sidebarDimension",
    "axisScalesMode", "xAxisDisplayMethod", "showYAxisGridLines", "secondaryAxes", "rightYAxis", "foxglovePanelTitle",
}
STATE_KEYS = {
    "paths", "isSynced", "xAxisMaxValue", "xAxisMinValue", "xAxisRange", "xAxisLabel", "timeWindowMode", "playbackBarPosition",
    "showPoints", "showLegend", "legendDisplay", "xAxisDisplayMethod", "foxglovePanelTitle",
}
RAW_KEYS = {
    "diffEnabled", "diffMethod", "diffTopicPath", "expansion", "defaultExpanded", "showFullMessageForDiff", "topicPath", "fontSize",
    "foxglovePanelTitle",
}


def load():
    return json.loads(LAYOUT.read_text())


def leaves(node):
    if isinstance(node, str):
        return [node]
    assert set(node) == {"first", "second", "direction", "splitPercentage"}, node
    assert node["direction"] in ("row", "column") and 0 < node["splitPercentage"] < 100
    return leaves(node["first"]) + leaves(node["second"])


def message_paths(layout):
    for panel, config in layout["configById"].items():
        for series in config.get("paths", []):
            yield panel, series["value"]
        if "topicPath" in config:
            yield panel, config["topicPath"]


def test_the_layout_has_foxglove_layout_structure():
    layout = load()
    assert set(layout) == {"configById", "globalVariables", "userNodes", "playbackConfig", "layout"}
    panels = leaves(layout["layout"])
    assert sorted(panels) == sorted(layout["configById"]) and len(set(panels)) == len(panels)
    for panel, config in layout["configById"].items():
        kind, _, name = panel.partition("!")
        assert name, panel
        allowed = {"Plot": PLOT_KEYS, "StateTransitions": STATE_KEYS, "RawMessages": RAW_KEYS}[kind]
        assert set(config) <= allowed, f"{panel}: {set(config) - allowed}"
        for series in config.get("paths", []):
            assert series["timestampMethod"] == "receiveTime" and series["enabled"] is True and series["label"]
        if kind == "Plot":
            assert config["xAxisVal"] == "timestamp" and config["timeWindowMode"] == "sliding" and config["followingViewWidth"] > 0


def test_every_message_path_names_a_served_topic_and_field():
    for panel, path in message_paths(load()):
        topic = next((t for t in sorted(SERVED, key=len, reverse=True) if path == t or path.startswith(t + ".")), None)
        assert topic is not None, f"{panel}: {path} is not a topic the live view serves"
        if path != topic:
            field = path[len(topic) + 1 :]
            assert field in SERVED[topic], f"{panel}: {topic} has no field {field}"


def test_it_plots_what_the_operator_watches():
    layout = load()
    plotted = {panel: {s["value"] for s in c.get("paths", [])} for panel, c in layout["configById"].items()}
    every = set().union(*plotted.values())

    def one_panel_with(*paths):
        return any(set(paths) <= values for values in plotted.values())

    assert one_panel_with("/telemetry.angle_rad")
    assert one_panel_with("/balance/tick.alpha_rad", "/balance/tick.est_alpha_rad")  # the angle and its estimate
    assert one_panel_with("/telemetry.cart_position_m")
    assert one_panel_with("/telemetry.commanded_velocity_m_s", "/telemetry.cart_velocity_m_s")  # commanded vs measured
    assert {"/balance/tick.est_x_m", "/balance/tick.est_x_dot_m_s", "/balance/tick.est_alpha_dot_rad_s"} <= every
    assert "/events.name" in every and any(c.get("topicPath") == "/events" for c in layout["configById"].values())
    assert {"/balance/tick.phase", "/balance/tick.energy_rad2_s2"} <= every  # the swing-up's phase and energy

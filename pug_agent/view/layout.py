"""The Foxglove layout of the view: the scene beside the agent's tables, the events and the deviation.

``docs/foxglove-layout.json`` is :func:`layout_json` for robot ``R1`` (a test keeps them equal);
``pug view --robot ID --write-layout FILE`` writes it for another robot.  Built with the Foxglove SDK's
own layout types (:mod:`foxglove.layouts`), so the file has the form Foxglove imports.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from pug_agent.view.scene import FRAME, topic


def layout(robot: str) -> fl.Layout:
    """A 3D panel (seen from above) of the scene and the plan; tables of beliefs, goals, intentions and
    controls; the events as a log; the robot's deviation from the predicted path over time."""

    def table(name: str) -> fl.TabItem:
        return fl.TabItem(
            title=name, content=fl.TablePanel(config=fl.TableConfig(topic_path=f"{topic(robot, name)}.rows"))
        )

    scene = fl.ThreeDeePanel(
        title=f"{robot}: world, plan and paths",
        config=fl.ThreeDeeConfig(
            follow_tf=FRAME,
            fixed_frame=FRAME,
            follow_mode="follow-none",
            camera_state=fl.ThreeDeeCameraState(
                perspective=False, distance=12.0, target_offset=(3.0, 0.0, 0.0)
            ),
            topics={
                topic(robot, "scene"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
                topic(robot, "plan"): fl.BaseRendererSceneUpdateTopicSettings(visible=True),
            },
        ),
    )
    tables = fl.TabContainer(tabs=[table(n) for n in ("beliefs", "goals", "intentions", "controls")])
    events = fl.LogPanel(title="events", config=fl.LogConfig(topic_to_render=topic(robot, "log")))
    deviation = fl.PlotPanel(
        title="distance from the predicted path (m)",
        config=fl.PlotConfig(paths=[fl.PlotSeries(value=f"{topic(robot, 'path')}.deviation")]),
    )
    right = fl.SplitContainer(
        direction="column",
        items=[
            fl.SplitItem(proportion=2, content=tables),
            fl.SplitItem(proportion=1, content=events),
            fl.SplitItem(proportion=1, content=deviation),
        ],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=3, content=scene), fl.SplitItem(proportion=2, content=right)],
        )
    )


def layout_json(robot: str) -> str:
    """The layout as the text of a file Foxglove imports (indented, one newline at the end)."""
    return json.dumps(json.loads(layout(robot).to_json()), indent=2) + "\n"

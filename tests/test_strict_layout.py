"""The strict UILayout stand-in: it catches the mistakes a permissive stand-in lets through,
and every FPC panel and UI list draws into it cleanly."""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import pytest

bpy = pytest.importorskip("bpy")

from strict_layout import OperatorProps, StrictLayout, draw_list_items, draw_panel  # noqa: E402

Draw = Callable[[StrictLayout, Any], Any]

MISTAKES: list[tuple[str, Draw, str]] = [
    ("misspelt method", lambda ui, s: ui.lable(text="x"), r"no attribute 'lable'.*'label'"),
    ("unknown keyword", lambda ui, s: ui.label(txt="x"), r"unknown keyword 'txt'.*'text'"),
    (
        "keyword of another function",
        lambda ui, s: ui.label(text="x", emboss=False),
        r"label\(\): unknown keyword 'emboss'.*valid: text",
    ),
    ("bad icon", lambda ui, s: ui.label(text="x", icon="CANCELL"), r"'CANCELL'.*'CANCEL'"),
    (
        "bad operator icon",
        lambda ui, s: ui.operator("fpc.cancel_job", icon="RENDER_STIL"),
        r"'RENDER_STIL' is not an item of 'icon'.*'RENDER_STILL'",
    ),
    (
        "bad enum parameter",
        lambda ui, s: ui.progress(factor=0.5, type="PIE"),
        r"'PIE' is not an item of 'type'.*valid: BAR, RING",
    ),
    (
        "missing required argument",
        lambda ui, s: ui.prop(s.fpc_rig),
        r"prop\(\): required parameter 'property' not given",
    ),
    (
        "missing required template_list argument",
        lambda ui, s: ui.template_list("FPC_UL_identities", "", s.fpc_rig, "identities"),
        r"required parameter 'active_dataptr'",
    ),
    (
        "optional argument by position",
        lambda ui, s: ui.label("Hello"),
        r"optional parameters must be keywords",
    ),
    ("wrong string type", lambda ui, s: ui.label(text=5), r"'text' expects STRING"),
    ("wrong bool type", lambda ui, s: ui.row(align="yes"), r"'align' expects BOOLEAN"),
    ("wrong float type", lambda ui, s: ui.split(factor="half"), r"'factor' expects FLOAT"),
    (
        "unknown operator",
        lambda ui, s: ui.operator("fpc.no_such_thing"),
        r"no operator 'fpc.no_such_thing' is registered",
    ),
    ("not an operator idname", lambda ui, s: ui.operator("FPC cancel"), r"not an operator idname"),
    (
        "unknown operator property",
        lambda ui, s: setattr(ui.operator("fpc.cancel_job"), "knd", "x"),
        r"'fpc.cancel_job' has no property 'knd'.*'kind'",
    ),
    (
        "bad operator enum value",
        lambda ui, s: setattr(ui.operator("fpc.set_key_half"), "half", "middle"),
        r"'middle' is not an item of 'half'.*valid: upper, lower, RULE",
    ),
    (
        "wrong operator property type",
        lambda ui, s: setattr(ui.operator("fpc.pick_proposal"), "pose", "3"),
        r"'pose' expects INT",
    ),
    (
        "unknown property on prop()",
        lambda ui, s: ui.prop(s.fpc_rig, "tagret"),
        r"FPC_PG_rig has no property 'tagret'.*'target'",
    ),
    (
        "plain Python data on prop()",
        lambda ui, s: ui.prop(SimpleNamespace(target=None), "target"),
        r"'data' expects POINTER \(bpy data\), got SimpleNamespace",
    ),
    (
        "unknown search collection",
        lambda ui, s: ui.prop_search(s.fpc_rig, "pose_action", bpy.data, "action"),
        r"BlendData has no property 'action'.*'actions'",
    ),
    (
        "search in a non-collection",
        lambda ui, s: ui.prop_search(s.fpc_rig, "pose_action", s.fpc_rig, "pose_source"),
        r"pose_source is ENUM, expected COLLECTION",
    ),
    (
        "unregistered UI list",
        lambda ui, s: ui.template_list(
            "FPC_UL_nothing", "", s.fpc_rig, "identities", s.fpc_rig, "active_identity"
        ),
        r"no UIList 'FPC_UL_nothing' is registered",
    ),
    (
        "active index not an int",
        lambda ui, s: ui.template_list(
            "FPC_UL_identities", "", s.fpc_rig, "identities", s.fpc_rig, "identities"
        ),
        r"identities is COLLECTION, expected INT",
    ),
    ("unknown menu", lambda ui, s: ui.menu("FPC_MT_nothing"), r"no Menu 'FPC_MT_nothing'"),
    ("unknown popover", lambda ui, s: ui.popover("FPC_PT_nothing"), r"no Panel 'FPC_PT_nothing'"),
    (
        "misspelt layout property",
        lambda ui, s: setattr(ui, "use_property_splitt", True),
        r"no property 'use_property_splitt'.*'use_property_split'",
    ),
    (
        "read-only layout property",
        lambda ui, s: setattr(ui, "direction", "VERTICAL"),
        r"direction = 'VERTICAL': the property is read-only",
    ),
    (
        "bad layout enum value",
        lambda ui, s: setattr(ui.row(), "operator_context", "INVOKE"),
        r"'INVOKE' is not an item of 'operator_context'.*'INVOKE_DEFAULT'",
    ),
    ("wrong layout property type", lambda ui, s: setattr(ui, "scale_y", "2"), r"expects FLOAT"),
]


@pytest.mark.parametrize("draw, message", [m[1:] for m in MISTAKES], ids=[m[0] for m in MISTAKES])
def test_a_mistake_raises_naming_the_call_and_the_choices(registered, draw, message):
    with pytest.raises(AssertionError, match=message):
        draw(StrictLayout(), registered)


def test_a_panel_with_a_mistake_fails_to_draw(registered):
    class Broken(bpy.types.Panel):
        bl_label = "Broken"

        def draw(self, context):
            self.layout.operator("fpc.cancel_job", text="Cancel", icon="CANCELED")

    with pytest.raises(AssertionError, match=r"operator\(operator='fpc.cancel_job'.*'CANCELED'"):
        draw_panel(Broken, bpy.context)


def test_valid_calls_are_recorded_and_containers_share_the_record(registered):
    rig = registered.fpc_rig
    ui = StrictLayout()
    assert ui.use_property_split is False and ui.operator_context == "INVOKE_DEFAULT"
    ui.use_property_split = True
    split = ui.split(factor=0.3, align=True)
    col = split.column(heading="Rig", align=True)
    col.scale_y, col.enabled, col.alignment = 1.5, False, "RIGHT"
    col.label(text="Hi", icon="INFO")
    col.prop(rig, "target", text="")
    col.prop_search(rig, "pose_action", bpy.data, "actions", icon="ACTION")
    grid = ui.grid_flow(row_major=True, columns=3, even_columns=True, align=True)
    grid.template_list("FPC_UL_identities", "", rig, "identities", rig, "active_identity", rows=3)
    grid.separator(factor=0.5, type="LINE")
    grid.progress(factor=0.25, text="1/4", type="RING")
    op = grid.operator("fpc.pick_proposal", text="A", depress=True, icon="CHECKMARK")
    op.half, op.pose = "lower", 3
    header, body = ui.panel("FPC_test_sub", default_closed=True)
    body.label(text="Inside")
    assert isinstance(split, StrictLayout) and isinstance(header, StrictLayout)
    assert ui.use_property_split and col.scale_y == 1.5 and col.alignment == "RIGHT"
    assert isinstance(op, OperatorProps) and op.values == {"half": "lower", "pose": 3}
    assert ui.operator("fpc.cancel_job").kind == ""  # an unset property reads its default
    names = [c.name for c in ui.calls]
    assert names[:5] == ["split", "column", "label", "prop", "prop_search"]
    assert split.calls is ui.calls  # one record for the whole tree
    assert ui.labels() == ["Hi", "Inside"] and ui.props() == ["target"]
    assert ui.operators() == ["fpc.pick_proposal", "fpc.cancel_job"]
    assert ui.drew("operator", operator="fpc.pick_proposal", depress=True)
    assert not ui.drew("operator", operator="fpc.pick_proposal", depress=False)
    (call,) = ui.find("progress")
    assert call.layout is grid and call.get("factor") == 0.25 and call.get("missing", 1) == 1


def _panels() -> list[type]:
    import fpc

    return [
        cls
        for module in fpc._modules()
        for cls in getattr(module, "CLASSES", ())
        if issubclass(cls, bpy.types.Panel)
    ]


def _draw_all(context: Any) -> dict[str, StrictLayout]:
    shown = [c for c in _panels() if getattr(c, "poll", None) is None or c.poll(context)]
    return {cls.__name__: draw_panel(cls, context) for cls in shown}


def test_every_fpc_panel_draws_in_an_empty_scene(registered):
    drawn = _draw_all(bpy.context)
    assert {cls.__name__ for cls in _panels()} == set(drawn)
    assert "Add the actor's video to start" in drawn["FPC_PT_take"].labels()


def test_every_fpc_panel_and_list_draws_with_a_rig_jobs_and_solve_proposals(
    registered, monkeypatch, tmp_path
):
    from fpc.fpc_addon.jobs import registry
    from fpc.fpc_addon.props import solve as props_solve
    from fpc.panels.rig import FPC_UL_identities
    from fpc.panels.solve import FPC_UL_keyframes

    scene = registered
    assert bpy.ops.fpc.add_sample_rig(identities=2) == {"FINISHED"}
    rig = scene.fpc_rig
    target = rig.target
    target.active_shape_key_index = 2
    scene.fpc_take.video = str(tmp_path / "actor.mp4")
    scene.fpc_rig.pose_source = "ACTION"
    arm = bpy.data.objects.new("Head", bpy.data.armatures.new("Head"))
    scene.collection.objects.link(arm)
    bpy.context.view_layer.update()  # evaluation gives the armature its pose
    scene.fpc_capture.head_target = arm
    # A running job of each kind (the training-data render among them) and a message.
    job = SimpleNamespace(status_text=lambda: "Working", done=1, total=4)
    kinds = ("take", "train_motion", "capture", "train_expression", "solve_prepare", "dataset")
    for kind in kinds:
        monkeypatch.setitem(registry.JOBS, kind, SimpleNamespace(task=job))
    message = "Train landmark model failed: data.npz: not a dataset; render one first"
    bpy.context.window_manager.fpc_runtime.job_message = message
    bpy.context.window_manager.fpc_runtime.job_level = "ERROR"
    # Loaded solve inputs with two cached proposals for the active keyframe.
    s = scene.fpc_solve
    for frame in (0, 5):
        s.keyframes.add().frame = frame
    s.proposal_half, s.method = "upper", "GP"
    scene.fpc_dataset.engine = "cycles"
    folder = str(props_solve.inputs_folder(s))
    inputs = SimpleNamespace(take_name="take", frame_count=10, library_names=["A", "B"])
    monkeypatch.setattr(props_solve.STATE, "inputs", inputs)
    monkeypatch.setattr(props_solve.STATE, "inputs_dir", folder)
    monkeypatch.setattr(props_solve.STATE, "proposal_key", (folder, 0, s.proposal_half, 6))
    monkeypatch.setattr(props_solve.STATE, "proposals", [0, 1])
    monkeypatch.setattr(props_solve.STATE, "icons", {1: 7})
    s.keyframes[0].upper_pose = 1

    context = SimpleNamespace(scene=scene, edit_object=target)  # the rig in Edit Mode
    drawn = _draw_all(context)
    assert {cls.__name__ for cls in _panels()} == set(drawn)
    main = drawn["FPC_PT_main"]
    assert main.drew("operator", operator="fpc.cancel_job", text="Cancel")
    assert [c.result.kind for c in main.find("operator")] == list(kinds)
    assert main.drew("label", text="Train landmark model failed: data.npz: not a", icon="CANCEL")
    assert main.drew("label", text="dataset; render one first", icon="BLANK1")
    assert [c.get("factor") for c in main.find("progress")] == [0.25] * len(kinds)
    assert "fpc.assign_landmark" in drawn["FPC_PT_rig"].operators()
    for name, kind in (("FPC_PT_dataset", "dataset"), ("FPC_PT_take", "take")):
        (cancel,) = [
            c for c in drawn[name].find("operator") if c.get("operator") == "fpc.cancel_job"
        ]
        assert cancel.result.kind == kind
    assert "fpc.render_dataset" not in drawn["FPC_PT_dataset"].operators()
    assert "cycles_samples" in drawn["FPC_PT_dataset"].props()
    assert drawn["FPC_PT_capture"].find("prop_search")
    solve = drawn["FPC_PT_solve"]
    picks = [c for c in solve.find("operator") if c.get("operator") == "fpc.pick_proposal"]
    assert [(c.get("depress"), c.get("icon")) for c in picks] == [
        (False, "NONE"),
        (True, "CHECKMARK"),
    ]
    assert [c.result.pose for c in picks] == [0, 1]
    assert solve.find("template_icon")[0].get("icon_value") == 7
    assert {"per_second", "sigma_upper", "smoothing"} <= set(solve.props())

    items = draw_list_items(FPC_UL_identities, context, rig, "identities", "active_identity")
    assert [c.get("icon") for c in items.find("label")] == ["SHAPEKEY_DATA", "OUTLINER_OB_MESH"]
    items = draw_list_items(FPC_UL_keyframes, context, s, "keyframes", "active_keyframe")
    assert items.labels()[:3] == ["0", "U: B", "L: -"]
    assert [c.result.index for c in items.find("operator")] == [0, 1]

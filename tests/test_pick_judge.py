"""The pick judge's rules on hand-built scenes with known answers, and the MuJoCo lift."""

import numpy as np
import pytest

from service.core.config import EndEffectorConfig, TwoFingerGripper
from service.core.geometry import make_transform, rotation_z
from service.grasping.grasp_geometry import gripper_rotation, suction_rotations
from training.eval.pick_judge import (
    JudgeRules,
    judge_grasp,
    judge_gripper,
    judge_suction,
)
from training.sim.parts import part_set
from training.sim.truth import SceneTruth

PARTS = {p.name: p for s in ("known", "novel") for p in part_set(s)}
EE = EndEffectorConfig()
RULES = JudgeRules()
BIN = (0.6, 0.4, 0.23)


def lying(name, x=0.0, y=0.0, z=0.0, turn=None):
    """A part at (x, y) resting with its frame's lowest face at height z."""
    part = PARTS[name]
    T = np.eye(4)
    if turn is not None:
        T[:3, :3] = turn
    extent = np.abs(T[:3, :3]) @ np.array(part.extent_m)
    T[:3, 3] = [x, y, z + extent[2] / 2]
    return part, T


def truth(*placed, pinned=None, T_world_bin=None):
    parts = [p for p, _ in placed]
    return SceneTruth(
        parts=parts,
        T_bin_parts=np.array([T for _, T in placed]),
        pinned=np.zeros(len(parts), bool) if pinned is None else np.asarray(pinned),
        T_world_bin=np.eye(4) if T_world_bin is None else T_world_bin,
        bin_size_m=BIN,
    )


def cup_at(x, y, z, normal=(0.0, 0.0, 1.0)):
    T = np.eye(4)
    T[:3, :3] = suction_rotations(np.array([normal], float))[0]
    T[:3, 3] = [x, y, z]
    return T


def fingers_at(x, y, z_tip, theta=0.0):
    T = np.eye(4)
    T[:3, :3] = gripper_rotation(theta)
    T[:3, 3] = [x, y, z_tip]
    return T


def suction(scene, T):
    return judge_suction(scene, T, EE.suction, RULES)


def test_a_cup_on_the_middle_of_a_free_light_box_picks_it():
    v = suction(truth(lying("box-cube-40")), cup_at(0, 0, 0.04))
    assert (v.success, v.cause, v.part) == (True, "picked", 0)


def test_a_cup_on_the_floor_or_in_the_air_picks_nothing():
    scene = truth(lying("box-cube-40"))
    assert suction(scene, cup_at(0.1, 0.05, 0.0)).cause == "off_part"
    assert suction(scene, cup_at(0, 0, 0.06)).cause == "off_part"  # 2 cm above the top


def test_a_cup_over_an_edge_does_not_seal():
    v = suction(truth(lying("box-cube-40")), cup_at(0.017, 0, 0.04))
    assert (v.success, v.cause) == (False, "no_seal")


def test_a_cup_on_a_face_turned_away_from_its_approach_does_not_seal():
    # the box's top is flat, but the cup comes in 30 degrees off its normal
    tilted = np.array([np.sin(np.radians(30)), 0.0, np.cos(np.radians(30))])
    assert suction(truth(lying("box-cube-40")), cup_at(0, 0, 0.04, tilted)).cause == "no_seal"


def test_a_cup_beyond_the_arms_reach_is_refused():
    steep = np.array([np.sin(np.radians(60)), 0.0, np.cos(np.radians(60))])
    assert suction(truth(lying("box-cube-40")), cup_at(0, 0, 0.04, steep)).cause == "reach"


def test_a_pinned_or_heavy_part_is_not_picked():
    assert suction(truth(lying("box-cube-40"), pinned=[True]), cup_at(0, 0, 0.04)).cause == (
        "pinned"
    )
    plate = truth(lying("plate-2holes-140"))  # 0.37 kg, the cup lifts 0.3
    assert suction(plate, cup_at(0.0, 0.0, 0.006)).cause == "payload"


def test_something_between_the_cup_and_its_contact_is_a_collision():
    scene = truth(lying("box-cube-40"), lying("box-flat-100", z=0.06))  # a box above the cube
    v = suction(scene, cup_at(0, 0, 0.04))
    assert (v.success, v.cause) == (False, "collision")


def test_the_lift_shows_a_part_dragged_out_with_the_one_picked():
    # a washer lies on the box; the truth says the box is free (the rule cannot see it), the
    # lift does: the washer comes up with the box
    scene = truth(lying("box-flat-100"), lying("washer-24", x=0.03, z=0.025))
    v = suction(scene, cup_at(-0.02, 0, 0.025))
    assert (v.success, v.cause, v.part) == (False, "dragged", 0)


def test_a_grasp_in_the_world_frame_is_judged_in_the_true_bin_frame():
    T_world_bin = make_transform(rotation_z(0.7), np.array([0.3, -0.2, 0.1]))
    scene = truth(lying("box-cube-40"), T_world_bin=T_world_bin)
    v = judge_grasp(scene, "suction", T_world_bin @ cup_at(0, 0, 0.04), None, EE)
    assert v.success
    missed = judge_grasp(scene, "suction", cup_at(0, 0, 0.04), None, EE)  # bin frame as world
    assert not missed.success


def gripper(scene, T, width, ee: TwoFingerGripper = EE.gripper):
    return judge_gripper(scene, T, width, ee, RULES)


def test_fingers_either_side_of_a_free_box_pick_it():
    v = gripper(truth(lying("box-cube-40")), fingers_at(0, 0, 0.025), 0.046)
    assert (v.success, v.cause, v.part) == (True, "picked", 0)


def test_fingers_around_nothing_or_too_shallow_fail():
    scene = truth(lying("box-cube-40"))
    assert gripper(scene, fingers_at(0.15, 0.1, 0.0), 0.046).cause == "off_part"
    assert gripper(scene, fingers_at(0, 0, 0.037), 0.046).cause == "slip"  # 3 mm deep


def test_a_finger_landing_on_a_neighbour_is_a_collision():
    scene = truth(lying("box-cube-40"), lying("box-cube-40", y=0.046))
    v = gripper(scene, fingers_at(0, 0, 0.025), 0.046)
    assert (v.success, v.cause) == (False, "collision")


def test_two_rods_between_the_fingers_are_two_parts():
    along_x = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    scene = truth(
        lying("rod-12x150", y=0.007, turn=along_x), lying("rod-12x150", y=-0.007, turn=along_x)
    )
    v = gripper(scene, fingers_at(0, 0, 0.004), 0.034)
    assert (v.success, v.cause) == (False, "two_parts")


def test_a_ball_gripped_near_its_top_slips():
    ball = PARTS["knob-ball-35"]
    scene = truth(lying("knob-ball-35"))
    top = float(scene.T_bin_parts[0][2, 3] + ball.extent_m[2] / 2)
    v = gripper(scene, fingers_at(0, 0, top - 0.007), 0.04)
    assert (v.success, v.cause) == (False, "slip")


def test_a_part_heavier_than_the_gripper_carries_is_refused():
    weak = TwoFingerGripper(max_payload_kg=0.2)
    scene, grasp = truth(lying("block-steel-60")), fingers_at(0, 0, 0.008)  # closing along y
    assert gripper(scene, grasp, 0.036, weak).cause == "payload"
    assert gripper(scene, grasp, 0.036).success


@pytest.mark.parametrize("theta", [0.0, np.pi / 4])
def test_the_gripper_verdict_does_not_depend_on_the_bin_frame_turn(theta):
    T_world_bin = make_transform(rotation_z(theta), np.array([0.1, 0.2, 0.0]))
    scene = truth(lying("box-cube-40"), T_world_bin=T_world_bin)
    v = judge_grasp(scene, "gripper", T_world_bin @ fingers_at(0, 0, 0.025), 0.046, EE)
    assert v.success


def test_a_picks_report_names_every_split_it_may_judge():
    """The report's table says which split each row is, the train split of a dataset of
    another seed (scenes to choose the service's rules on) included, and an empty one reads
    n/a rather than failing."""
    from training.eval.picks import PICK_SPLITS, markdown, summarize

    empty = {"summary": summarize([]), "scenes": []}
    report = {"url": "http://127.0.0.1:1", "top_k": 5, "results": {"gripper": {}}}
    report["results"]["gripper"] = {split: empty for split in PICK_SPLITS}
    text = markdown(report)
    assert "train" in PICK_SPLITS
    for label in PICK_SPLITS.values():
        assert f"| gripper | {label} |" in text
    assert "n/a" in text


def test_the_splits_chart_draws_each_figure_as_a_bar_of_its_height():
    """A bar per figure and split, its height the figure's share of the axis; a missing figure
    leaves a gap, the same colour names the same figure in every split."""
    from training.eval.charts import bar_chart

    image = bar_chart({"val": {"a": 0.5, "b": None}, "test1": {"a": 1.0, "b": 0.25}}, "t", "y")
    legend = 40  # rows below the title and the legend's swatches

    def bars(color: tuple[int, int, int]) -> list[int]:
        """Heights in rows of the runs of columns painted `color`, left to right."""
        painted = (image[legend:] == color).all(axis=2)
        columns = np.flatnonzero(painted.any(axis=0))
        runs = np.split(columns, np.flatnonzero(np.diff(columns) > 1) + 1)
        return [int(painted[:, run].sum(axis=0).max()) for run in runs]

    a, b = bars((30, 110, 220)), bars((220, 80, 30))
    assert len(a) == 2 and len(b) == 1  # "b" of val is missing: no bar
    assert abs(a[0] / a[1] - 0.5) < 0.03 and abs(b[0] / a[1] - 0.25) < 0.03


@pytest.mark.slow
@pytest.mark.parametrize("transport", ["http", "grpc"])
def test_graspd_eval_picks_judges_a_running_servers_grasps(
    server, tiny_dataset, tmp_path, transport
):
    import json

    from training.cli.graspd_eval import main
    from training.data.labelled_scene import annotated_good
    from training.eval.pick_judge import CAUSES

    port = server.http_port if transport == "http" else server.grpc_port
    out = tmp_path / "picks"
    argv = ["picks", "--data", str(tiny_dataset), "--url", f"{transport}://127.0.0.1:{port}"]
    argv += ["--effector", "suction", "gripper", "both"]
    assert main([*argv, "--splits", "test1", "--out", str(out)]) == 0
    report = json.loads((out / "picks.json").read_text())
    manifest = json.loads((tiny_dataset / "manifest.json").read_text())
    assert report["generator_seeds"] == {k: v["seed"] for k, v in manifest["sets"].items()}
    # the server's defaults: the suction network, the gripper hybrid (see ServerSettings)
    for effector, scorer in (("suction", "model"), ("gripper", "hybrid")):
        entry = report["results"][effector]["test1"]
        (scene,) = entry["scenes"]
        assert scene["scorer"] == scorer and 1 <= len(scene["verdicts"]) <= 5
        assert {v["cause"] for v in scene["verdicts"]} <= set(CAUSES)
        summary = entry["summary"]
        assert summary["scenes"] == 1 and summary["refused"] == 0
        assert summary["top1_success"] in (0.0, 1.0)
        good = annotated_good(tiny_dataset / "scenes" / scene["scene"])[effector]
        assert scene["annotated_good"] is good and summary["annotated_good"] == float(good)
    assert "top-1 success" in (out / "picks.md").read_text()
    assert "a good grasp annotated" in (out / "picks.md").read_text()
    for effector in ("suction", "gripper", "both"):  # the splits against their ceiling
        assert (out / f"splits-{effector}.png").stat().st_size > 0
    (both,) = report["results"]["both"]["test1"]["scenes"]  # a cell holding both tools
    assert both["scorer"] == "model + hybrid" and len(both["verdicts"]) == 5
    rates = [v["pick_rate"] for v in both["verdicts"]]
    assert rates == sorted(rates, reverse=True)  # the answer's order across the two
    for v in both["verdicts"]:  # each judged as the same grasp asked of its tool alone
        (scene,) = report["results"][v["end_effector"]]["test1"]["scenes"]
        alone = [w for w in scene["verdicts"] if w["T_world_tool"] == v["T_world_tool"]]
        assert [w["success"] for w in alone] == [v["success"]]


@pytest.mark.slow
def test_graspd_eval_clear_runs_a_small_bin_until_empty_or_five_failures(server, tmp_path):
    import json

    from training.cli.graspd_eval import main
    from training.eval.clearing import MAX_FAILURES_IN_A_ROW
    from training.eval.pick_judge import CAUSES

    out = tmp_path / "clear"
    argv = ["clear", "--url", f"http://127.0.0.1:{server.http_port}", "--bins", "1", "--seed", "5"]
    argv += ["--parts", "known", "--parts-per-bin", "3", "3", "--effector", "suction", "both"]
    assert main([*argv, "--out", str(out)]) == 0
    report = json.loads((out / "clearing.json").read_text())
    both = report["results"]["both"]["known"]
    for a in both["bins"][0]["attempts"]:  # the answer's top-1 over both, judged as its own
        assert "score" not in a or a["end_effector"] in ("suction", "gripper")
    assert sum(both["summary"]["picked_by"].values()) == both["summary"]["cleared"]
    entry = report["results"]["suction"]["known"]
    (run,) = entry["bins"]
    attempts = run["attempts"]
    assert run["parts"] == 3 and run["cleared"] == sum(a["success"] for a in attempts)
    assert {a["cause"] for a in attempts} <= set(CAUSES)
    # a part leaves the bin on each success, and only then
    assert attempts[0]["left"] == 3
    for i in range(1, len(attempts)):
        assert attempts[i]["left"] == attempts[i - 1]["left"] - attempts[i - 1]["success"]
    # each request carries the grasps that failed since the last pick as avoid regions (this
    # bin's cup first proposes a part too heavy for it, so regions are sent)
    assert max(a["avoided"] for a in attempts) > 0
    failed_since = 0
    for a in attempts:
        assert a["avoided"] == failed_since
        failed_since = 0 if a["success"] else failed_since + ("score" in a)
    if run["cleared"] < 3:
        assert [a["success"] for a in attempts[-MAX_FAILURES_IN_A_ROW:]] == [False] * 5
    summary = entry["summary"]
    assert summary["attempts"] == len(attempts) and summary["parts"] == 3
    assert summary["within_payload"] <= 3 and summary["picked_by"].keys() <= {"suction"}
    assert sum(summary["left_in_bin"].values()) == 3 - run["cleared"] == len(run["left_in_bin"])
    assert {a["part"] for a in attempts if a.get("part")} <= set(run["drawn"])
    assert set(entry["pickable_alone"]) == set(run["drawn"])
    assert summary["pickable_alone"] == sum(entry["pickable_alone"][n] for n in run["drawn"])
    assert "could pick lying alone" in (out / "clearing.md").read_text()


@pytest.mark.slow
def test_a_part_no_tool_can_hold_is_not_pickable_lying_alone():
    """The ceiling of a clearing run: a 6 mm steel plate of 0.37 kg is too heavy for the cup
    and too thin for the fingers in every pose; an 8 mm rod is the gripper's, never the cup's."""
    from training.data.generate import GeneratorConfig
    from training.eval.pickable import pickable_alone
    from training.sim.parts import part_set

    generator = GeneratorConfig()
    parts = {p.name: p for p in part_set("known")}
    assert pickable_alone(parts["plate-2holes-140"], ["suction", "gripper"], generator) == 0.0
    assert pickable_alone(parts["rod-8x80"], ["suction"], generator) == 0.0
    assert pickable_alone(parts["rod-8x80"], ["gripper"], generator) == 1.0


def test_graspd_eval_clear_refuses_an_avoid_radius_the_server_would(capsys):
    from training.cli.graspd_eval import main

    for radius, words in (("0.7", "less than or equal to 0.5"), ("abc", "not a number")):
        with pytest.raises(SystemExit) as refused:
            main(["clear", "--url", "http://127.0.0.1:1", "--avoid-radius", radius])
        assert refused.value.code == 2
        assert words in capsys.readouterr().err

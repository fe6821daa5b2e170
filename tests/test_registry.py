"""The scene registry owns the list of scenes: a scene registered here, in the test, with no
other edit, is in the schema, in `campaign --help`, in validation (its own parameters accepted,
another scene's refused, its own check applied), in the size limits, in the variable table and
runs through the worker's entry point. Every shipped scene names only parameters of the table."""
import pytest

from pipeline import cli
from pipeline.campaign import parse_campaign, scene_names, scene_params, schema_table
from pipeline.campaign.limits import task_memory
from pipeline.errors import CampaignError
from pipeline.execute import run_task
from pipeline.scenes import SCENES, register, unregister
from pipeline.store.variables import VARIABLES


@pytest.fixture
def toy():
    def refuse_cold(p):
        return ("temperature", "the toy scene needs a temperature") if p["temperature"] == 0 \
            else None

    @register("toy", outputs=("toy_energy",), params=("reference_accuracy",),
              memory=(0.0, 123.0), check=refuse_cold, check_params=("temperature",),
              variables={"toy_energy": ("J", "energy of the toy scene")})
    def toy_scene(params):
        """A scene that only reads its parameters."""
        return {"outputs": {"toy_energy": params["reference_accuracy"] * params["E"]},
                "status": "converged", "message": ""}
    yield "toy"
    unregister("toy")


def test_a_registered_scene_is_everywhere(toy):
    assert toy in scene_names()
    # the schema says which scenes use its own parameter, the help lists the scene
    line = next(r for r in schema_table().splitlines() if r.lstrip().startswith("reference_acc"))
    assert "toy" in line and "convergence" in line
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["campaign"]
    assert "toy" in sub.format_help()
    # validation: its own parameter accepted, another scene's refused, its check applied
    c = parse_campaign("name: t\nscene: toy\nparams:\n  reference_accuracy: 1.0e-8\n")
    assert c.fixed["reference_accuracy"] == 1e-8 and "boundary" not in c.fixed
    assert set(scene_params(toy)) == set(c.fixed)
    with pytest.raises(CampaignError, match=r"params\.strain_tol: unknown key"):
        parse_campaign("name: t\nscene: toy\nparams:\n  strain_tol: 1.0e-6\n")
    with pytest.raises(CampaignError, match=r"params\.temperature: the toy scene needs"):
        parse_campaign("name: t\nscene: toy\nparams:\n  temperature: 0.0\n")
    # limits and variables come with the registration; the worker runs it
    assert task_memory(toy, 1000) - task_memory(toy, 0) == pytest.approx(123.0 * 1000)
    assert VARIABLES["toy_energy"] == ("J", "energy of the toy scene")
    out = run_task(toy, dict(c.fixed, N=2, n_cells=None), "k" * 64)
    assert out["status"] == "converged" and out["outputs"]["toy_energy"] == 1e-8 * c.fixed["E"]


def test_unregistering_removes_the_scene_and_its_variables(toy):
    unregister(toy)
    assert toy not in SCENES and "toy_energy" not in VARIABLES
    with pytest.raises(CampaignError, match="scene: expected one of"):
        parse_campaign("name: t\nscene: toy\n")


def test_a_name_registered_twice_and_a_variable_redefined_are_refused(toy):
    with pytest.raises(ValueError, match="registered twice"):
        register(toy, outputs=())(lambda p: {})
    with pytest.raises(ValueError, match="already defined"):
        register("toy2", outputs=(), variables={"strain": ("m", "not a strain")})(lambda p: {})
    assert "toy2" not in SCENES


def test_a_scene_naming_an_unknown_parameter_is_refused_by_name():
    register("toy3", outputs=(), params=("no_such_parameter",))(lambda p: {})
    try:
        with pytest.raises(ValueError, match="no_such_parameter"):
            scene_params("toy3")
    finally:
        unregister("toy3")


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_every_shipped_scene_names_parameters_of_the_table(scene):
    assert set(SCENES[scene].params) <= set(scene_params(scene))
    assert all(v in VARIABLES for v in SCENES[scene].outputs)

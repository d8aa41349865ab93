"""What the docs list that the code also says: the extras table of docs/interfaces.md is
pyproject.toml's ``[project.optional-dependencies]``; the extra ``acr`` names when an import fails
(``acr_flight/cli.py``) brings that module, and the table names it for the commands ``acr`` does.
The README's first flight config is one the shipped policies fly."""

from __future__ import annotations

import argparse
import re
from importlib.metadata import PackageNotFoundError, packages_distributions, requires

import pytest
import tomllib
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from acr_flight import cli
from acr_flight.actor import SCHEMES
from acr_flight.commands.common import load_actor
from acr_flight.config import load_config
from acr_flight.resources import paper_config, shipped_policy
from helpers import ROOT

PROJECT = "acr-flight"


def pyproject_extras() -> dict[str, tuple[set[str], set[str]]]:
    """Each extra's (packages, extras it includes), as pyproject.toml declares them."""
    declared = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    out = {}
    for extra, reqs in declared.items():
        parsed = [Requirement(r) for r in reqs]
        packages = {canonicalize_name(r.name) for r in parsed if canonicalize_name(r.name) != PROJECT}
        included = {e for r in parsed if canonicalize_name(r.name) == PROJECT for e in r.extras}
        out[extra] = (packages, included)
    return out


def doc_extras() -> dict[str, tuple[set[str], set[str], str]]:
    """docs/interfaces.md's table under Installing: each extra's (packages, extras it includes, what
    it is for)."""
    text = (ROOT / "docs" / "interfaces.md").read_text()
    section = text.split("## Installing", 1)[1].split("\n## ", 1)[0]
    out = {}
    for line in section.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not re.fullmatch(r"`\w+`", cells[0]):
            continue
        items = [i.strip() for i in cells[1].split(",")]
        packages = {canonicalize_name(i) for i in items if not i.startswith("`")}
        included = {i.strip("`") for i in items if i.startswith("`")}
        out[cells[0].strip("`")] = (packages, included, cells[2])
    return out


PYPROJECT, DOC = pyproject_extras(), doc_extras()


def packages_of(extra: str) -> set[str]:
    """What installing ``extra`` brings, its included extras' packages too."""
    packages, included = PYPROJECT[extra]
    return packages.union(*(packages_of(e) for e in included))


def brought_by(extra: str) -> set[str]:
    """What installing ``extra`` brings here: its packages and, as installed, what they require."""
    seen, todo = set(), list(packages_of(extra))
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        seen.add(name)
        try:
            reqs = [Requirement(r) for r in requires(name) or []]
        except PackageNotFoundError:
            continue
        todo += [canonicalize_name(r.name) for r in reqs if r.marker is None or r.marker.evaluate({"extra": ""})]
    return seen


def test_the_docs_list_every_extra_with_what_pyproject_installs_for_it():
    assert sorted(DOC) == sorted(PYPROJECT)
    for extra, (packages, included, _) in DOC.items():
        assert (packages, included) == PYPROJECT[extra], extra


@pytest.mark.parametrize("module,extra", sorted(cli.EXTRAS.items()))
def test_the_extra_acr_names_for_a_missing_module_installs_it(module, extra):
    dists = {canonicalize_name(d) for d in packages_distributions().get(module, [])}
    assert dists, f"{module} is not installed here: no distribution to check"
    assert dists & brought_by(extra), f"[{extra}] brings none of {dists}, which provide {module}"


@pytest.mark.parametrize("command,extra", sorted(cli.COMMAND_EXTRAS.items()))
def test_the_docs_name_the_command_an_extra_is_named_for(command, extra):
    assert f"`acr {command}`" in DOC[extra][2]


def test_the_commands_the_extras_table_names_exist():
    parser = cli.build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    named = {c for _, _, used_for in DOC.values() for c in re.findall(r"`acr (\w+)", used_for)}
    assert named and named <= set(commands), named - set(commands)


def test_the_first_flight_config_is_the_papers_mission_made_short_for_the_shipped_policies():
    first, paper = load_config(ROOT / "mission_configs" / "first_flight.yaml"), load_config(paper_config())
    for scheme in SCHEMES:
        load_actor(shipped_policy(scheme), first)  # refused where the fleet or the observation differ
    assert first.episode.num_steps * first.episode.step_s <= 60.0 < paper.episode.num_steps * paper.episode.step_s
    assert first.map.width_m * first.map.height_m < paper.map.width_m * paper.map.height_m

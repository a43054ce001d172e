"""The package layout: a subpackage per stage, one concept per module, imports one way.

* No import cycles between modules, counting imports inside functions and under
  ``if TYPE_CHECKING:`` (a function-level import that dodges a cycle hides a layering
  problem; it does not remove it).
* Core code never imports the CLI.
* Modules stay short (:data:`MAX_LINES`); the few that are longer say why in
  :data:`LONG_MODULES`, and the reason must still hold (the module still exists and is
  still long).
* The public API of the previous release still resolves (:data:`PUBLIC_NAMES`), less
  the aliases that were removed on purpose (CHANGELOG).
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

import wavesync_motion

PACKAGE = Path(wavesync_motion.__file__).parent
ROOT = PACKAGE.parent

#: The stages, in pipeline order, and the foundation modules every stage may use.
STAGES = ("robot_model", "mocap", "gestures", "speech", "scripting", "planning", "pipeline", "checks", "live",
          "outputs", "cli")
FOUNDATION = ("_errors", "_io", "_paths", "_parallel", "limits", "numerics")

#: Longest module [lines] that holds one concept.
MAX_LINES = 600

#: Modules allowed to be longer, each with the reason (one concept that is that long).
LONG_MODULES: dict[str, str] = {}

#: ``import wavesync_motion as ws; ws.<name>`` of the release before the stage layout.
PUBLIC_NAMES = (
    "Audit", "Chunk", "Clip", "Composition", "DEFAULT_SIGMA_S", "DMP", "DemoRejected", "DialogueResult",
    "GestureLibrary", "GestureRequest", "HumanMotion", "InfeasibleBlend", "InfeasibleGesture", "InfeasibleTrajectory",
    "InputError", "JointLimits", "LLMConfig", "LLMError", "LimitReport", "Modulation", "Plan", "PreparedGesture",
    "ProfileError", "RetargetOptions", "RetargetReport", "Retargeter", "Robot", "RobotMotion", "RobotProfile",
    "Rollout", "SIW", "SayResult", "ScheduledGesture", "SchedulerParams", "Script", "Segment", "Skeleton", "Speech",
    "StreamingPlanner", "Style", "Timings", "ToppraFailure", "Trajectory", "UnknownGesture", "WavesyncError",
    "Word", "WordTiming", "__version__", "align", "cap_style_to_limits", "check_limits", "consensus",
    "default_skeleton", "event_weighted", "export_html", "forward_kinematics", "hbs", "insert_pauses", "jerk",
    "load_amass", "load_robot_motion", "load_timings", "load_trajectory", "pam", "plan_dialogue", "position_report",
    "prepare", "say", "scenario_average", "scenario_scores", "schedule", "script_from_text",
    "self_collision_distances", "serve", "style_for_emotion", "synthesize", "topp_min_duration",
)
#: Removed on purpose (deprecated aliases; CHANGELOG "Removed").
REMOVED_NAMES = ("ToppraError",)


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(ROOT).with_suffix("").parts
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        out[name] = path
    return out


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """Every package module that ``name`` imports, wherever the import statement is."""
    is_package = path.name == "__init__.py"
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - (node.level - 1)]
                target = ".".join(base + ([node.module] if node.module else []))
            elif node.module and node.module.split(".")[0] == "wavesync_motion":
                target = node.module
            else:
                continue
            candidates = [target] + [f"{target}.{alias.name}" for alias in node.names]
        elif isinstance(node, ast.Import):
            candidates = [alias.name for alias in node.names]
        else:
            continue
        found |= {c for c in candidates if c in modules and c != name}
    return found


@pytest.fixture(scope="module")
def graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def test_the_tree_is_the_stages_and_the_foundation():
    children = {p.name.removesuffix(".py") for p in PACKAGE.iterdir()
                if (p.suffix == ".py" and p.name != "__init__.py") or (p / "__init__.py").is_file()}
    assert children == set(STAGES) | set(FOUNDATION)


def test_no_import_cycles(graph):
    # the package's own __init__ re-exports lazily (importlib) and is the API, not a layer
    edges = {m: {t for t in ts if t != "wavesync_motion"} for m, ts in graph.items() if m != "wavesync_motion"}
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:               # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(edges.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    assert not cycles, cycles


def test_core_never_imports_the_cli(graph):
    bad = {m: sorted(t for t in ts if t.startswith("wavesync_motion.cli"))
           for m, ts in graph.items() if not m.startswith("wavesync_motion.cli")}
    assert not {m: ts for m, ts in bad.items() if ts}


def test_foundation_modules_import_no_stage(graph):
    for name in FOUNDATION:
        stages = {t for t in graph[f"wavesync_motion.{name}"] if t.count(".") and t.split(".")[1] in STAGES}
        assert not stages, (name, stages)


def test_modules_are_short_or_say_why():
    long = {name: len(path.read_text(encoding="utf-8").splitlines()) for name, path in _modules().items()}
    long = {name: n for name, n in long.items() if n > MAX_LINES}
    assert set(long) <= set(LONG_MODULES), {n: long[n] for n in set(long) - set(LONG_MODULES)}
    stale = set(LONG_MODULES) - set(long)
    assert not stale, f"no longer long (drop from LONG_MODULES): {sorted(stale)}"


def test_the_previous_public_api_still_resolves():
    missing = [name for name in PUBLIC_NAMES if name not in REMOVED_NAMES and not hasattr(wavesync_motion, name)]
    assert not missing
    for name in REMOVED_NAMES:
        assert not hasattr(wavesync_motion, name), name
        assert name not in wavesync_motion.__all__


def test_the_readme_map_names_every_module():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    unnamed = []
    for name, path in _modules().items():
        rel = path.relative_to(PACKAGE).as_posix()
        if path.name == "__init__.py" and name.count(".") == 1:   # a stage: its folder is named
            rel = rel.removesuffix("__init__.py")
        elif path.name == "__init__.py":
            continue
        if f"`{rel}`" not in readme and f"`{Path(rel).name}`" not in readme:
            unnamed.append(rel)
    assert not unnamed, unnamed


def test_the_docs_import_what_exists():
    """Every ``import`` of the package in the README's and docs' Python examples, and
    every dotted ``wavesync_motion.x.y`` they name, resolves in this tree."""
    import importlib
    import re

    texts = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    missing = []
    for path in texts:
        text = path.read_text(encoding="utf-8")
        for block in re.findall(r"```python\n(.*?)```", text, flags=re.S):
            for line in block.splitlines():
                if re.match(r"(from wavesync_motion\S* import |import wavesync_motion)", line.strip()):
                    try:
                        exec(line.strip(), {})     # noqa: S102 - an import line of our own docs
                    except ImportError as exc:
                        missing.append(f"{path.name}: {line.strip()} ({exc})")
        for dotted in set(re.findall(r"wavesync_motion(?:\.[A-Za-z_]\w*)+", text)):
            parts = dotted.split(".")
            for k in range(len(parts), 0, -1):
                try:
                    obj = importlib.import_module(".".join(parts[:k]))
                except ImportError:
                    continue
                for attr in parts[k:]:
                    obj = getattr(obj, attr, None)
                if obj is None:
                    missing.append(f"{path.name}: {dotted}")
                break
    assert not missing, missing

"""The package's layout: no module takes a private name from another, and a user's own ``optimizers`` or
``scenes`` in the working folder cannot shadow silenv's. (The layers and the absence of import cycles are
checked by import-linter in ``make test``, with the contracts in pyproject.toml.)"""

import ast
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import silenv

ROOT = Path(silenv.__file__).resolve().parent.parent
SOURCES = {"silenv": ROOT / "silenv", "silenv.optimizers": ROOT / "optimizers"}


def _modules():
    for package, folder in SOURCES.items():
        for path in sorted(folder.rglob("*.py")):
            if package == "silenv" and "optimizers" in path.relative_to(folder).parts[:1]:
                continue
            parts = path.relative_to(folder).with_suffix("").parts
            name = ".".join((package, *parts)).removesuffix(".__init__")
            yield name, path


def _private_imports(name, path):
    """``from X import _y`` where X is another silenv module (a name private to X); a package's private module
    (``silenv.rendering._raster``) may be imported by the modules of that package only."""
    package = name.rpartition(".")[0]
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 \
                and node.module.startswith("silenv") and node.module != name:
            for alias in node.names:
                private = alias.name.startswith("_") and not alias.name.startswith("__")
                own_private_module = node.module == package and (ROOT / "silenv" / package.partition(".")[2]
                                                                 / f"{alias.name}.py").is_file()
                if private and not own_private_module:
                    yield f"{path.relative_to(ROOT)}:{node.lineno}: from {node.module} import {alias.name}"


def test_no_module_imports_a_private_name_of_another():
    found = [line for name, path in _modules() for line in _private_imports(name, path)]
    assert found == [], "private names taken across modules:\n" + "\n".join(found)


def test_every_module_is_in_a_layer():
    layers = {"core", "optimizers", "model", "rendering", "input", "tracking", "output", "learning", "experiments",
              "cli", "scenes"}
    loose = [name for name, _ in _modules() if name.count(".") == 1 and name.split(".")[1] not in layers
             and name not in ("silenv.__main__",)]
    assert loose == [], f"modules outside the layers: {loose}"


def test_a_users_optimizers_and_scenes_in_the_working_folder_do_not_shadow_silenvs(tmp_path):
    (tmp_path / "optimizers.py").write_text("raise ImportError('the user\\'s own optimizers module')\n")
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "__init__.py").write_text("")
    (tmp_path / "scenes" / "mine.json").write_text("{}")
    code = textwrap.dedent("""
        import silenv
        import silenv.optimizers
        assert silenv.available_scenes() == ["body", "hand"], silenv.available_scenes()
        result = silenv.build(frames=2, resolution="40x30").track()
        print(len(result.records), silenv.optimizers.__name__)
    """)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}  # the folder first on the path, as a user's cwd is
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["2", "silenv.optimizers"]


def test_the_wheel_ships_the_licence_the_type_hints_scenes_and_extras(tmp_path):
    """What a user installing from PyPI gets: the MIT licence file, py.typed (type checkers read silenv's hints),
    the scenes, the shipped networks, both installed subpackages, classifiers and the extras including ``all``; and
    setuptools finds every importable folder among the packages (it warns of those it would ignore)."""
    import zipfile

    # built as pip builds it for a user: in an isolated environment with pyproject's setuptools (a fresh venv's own
    # setuptools can be older than the licence-files metadata needs)
    built = subprocess.run([sys.executable, "-m", "pip", "wheel", "--verbose", "--no-deps", "-w",
                            str(tmp_path), str(ROOT)], check=True, capture_output=True, text=True, timeout=300)
    assert "absent from the `packages` configuration" not in built.stdout + built.stderr
    (wheel,) = tmp_path.glob("silenv-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = set(archive.namelist())
        metadata = next(archive.read(n).decode() for n in names if n.endswith(".dist-info/METADATA"))
    assert "silenv/py.typed" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)
    assert {"silenv/scenes/hand.xml", "silenv/optimizers/hybrid.py", "silenv/rendering/_raster.py"} <= names
    shipped = {f"silenv/learning/networks/{n}/proposal.{e}" for n in ("hand", "body", "hand-recovery", "body-recovery")
               for e in ("pt", "json")}
    assert {n for n in names if n.startswith("silenv/learning/networks/")} == shipped
    assert not any(n.startswith(("optimizers/", "scenes/", "tests/")) for n in names)
    assert "License-Expression: MIT" in metadata and "Classifier: Typing :: Typed" in metadata
    extras = {line.split(":", 1)[1].strip() for line in metadata.splitlines() if line.startswith("Provides-Extra:")}
    assert {"all", "rl", "viewer", "distributed", "nevergrad", "rerun"} <= extras


def test_the_command_line_starts_without_pytorch_or_stable_baselines3():
    """``silenv track`` and ``--help`` need neither: they load on first use (training, a trained policy or network)."""
    code = "import sys, silenv.cli; print(sorted(m for m in ('torch', 'stable_baselines3') if m in sys.modules))"
    done = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=120)
    assert done.stdout.strip() == "[]"

"""README.md tells the truth: its Python example runs, its commands exist."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_python_example_runs(monkeypatch) -> None:
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, re.S)
    assert blocks
    monkeypatch.chdir(ROOT)
    ns: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), ns)
    assert ns["image"].shape == (180, 320, 3) and ns["image"].max() > 0
    assert ns["image2"].shape[2] == 3


def test_readme_starts_with_install_and_test_commands() -> None:
    text = (ROOT / "README.md").read_text()
    cmds = re.findall(r"```sh\n(.*?)\n```", text, re.S)[:2]
    assert "pip install" in cmds[0] and "beamslc render" in cmds[0]
    ci = (ROOT / ".ci" / "run").read_text()
    assert cmds[1].strip() in ci


def test_readme_architecture_names_every_module() -> None:
    table = (ROOT / "README.md").read_text().split("## Architecture", 1)[1].split("\n## ", 1)[0]
    package = ROOT / "beamsl"
    folders = {p.name for p in package.iterdir() if (p / "__init__.py").is_file()}
    # `lang/check.py` names a module of beamsl/lang/, a bare `cli.py` one at the top level;
    # `tests/z.py` and `runtime/*.cl` name none
    named = {f"{d}/{m}" for d, m in re.findall(r"(?<![/\w])(\w+)/(\w+)\.py", table) if d in folders}
    named |= set(re.findall(r"(?<![/\w])(\w+)\.py", table))
    modules = {str(p.relative_to(package).with_suffix("")) for p in package.rglob("*.py")
               if p.name != "__init__.py"} | {"__init__"}
    assert modules <= named, f"README's architecture table misses {sorted(modules - named)}"
    assert named <= modules, f"README names modules that do not exist: {sorted(named - modules)}"

"""The README's layout names every module, and its Python example runs."""

import re
import subprocess
import sys


def _section(readme: str, heading: str) -> str:
    start = readme.index(f"## {heading}")
    return readme[start:readme.index("\n## ", start + 1)]


def test_the_layout_names_every_module(repo_root):
    layout = _section((repo_root / "README.md").read_text(), "Layout")
    listed = set(re.findall(r"[A-Za-z_]+", layout))
    modules = {path.stem if path.stem != "__init__" else path.parent.name
               for path in (repo_root / "src").glob("*/*/**/*.py")
               if path.stem != "__main__" and "__pycache__" not in path.parts}
    assert modules - listed == set()


def test_the_python_example_runs(repo_root, tmp_path):
    layout = _section((repo_root / "README.md").read_text(), "Layout")
    example = re.search(r"```python\n(.*?)```", layout, re.DOTALL).group(1)
    done = subprocess.run([sys.executable, "-c", example], cwd=repo_root, capture_output=True,
                          text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.split()
    assert len(lines) == 14  # (time, R) at 0, 5, ..., 30 s
    assert [float(t) for t in lines[::2]] == [0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0]
    assert all(0.0 < float(r) < 30.0 for r in lines[1::2])


def test_the_readme_lists_every_bridge_parameter_as_the_node_declares_it(repo_root):
    from jelly_analysis_node.ros.bridge_node import PARAMETERS
    from jelly_msgs_py.parameters import markdown_table

    readme = (repo_root / "README.md").read_text()
    table = "\n".join("  " + line for line in markdown_table(PARAMETERS).splitlines())
    assert table in readme, "README's bridge table: regenerate it from parameters.markdown_table"

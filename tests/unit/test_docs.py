"""The README stays a user's page (<= 250 lines, the two commands first), its task file is a valid task,
and every relative link of README.md and docs/*.md names a file that exists."""

import pathlib
import re

from cc_viz.task.load import load_task

ROOT = pathlib.Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_the_readme_is_short_and_starts_with_the_two_commands():
    lines = README.splitlines()
    assert len(lines) <= 250
    block = README.split("```bash\n", 1)[1].split("```", 1)[0].splitlines()
    assert block[0].split("#")[0].strip() == "python -m pip install -e . && python app.py"
    assert block[1].split("#")[0].strip() == 'python -m pip install -e ".[test,ray]" && python -m pytest'


def test_the_readmes_own_task_is_a_valid_task(tmp_path):
    toml = re.search(r"```toml\n(.*?)```", README, re.S).group(1)
    path = tmp_path / "press.toml"
    path.write_text(toml, encoding="utf-8")
    task = load_task(str(path))
    assert task.name == "press" and task.contact_names == ("table",) and len(task.segments) == 1


def test_every_relative_link_of_the_docs_exists():
    pages = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    assert {p.name for p in pages} >= {"README.md", "guide.md", "tasks.md", "api.md", "benchmarks.md",
                                       "benchmarks-history.md", "design.md"}
    missing = []
    for page in pages:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if "://" not in target and not (page.parent / target).exists():
                missing.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not missing, missing

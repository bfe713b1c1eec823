"""README.md stays true: its Python tour runs as written, its test command is the one CI runs."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text(encoding="utf-8")


def test_python_tour_runs(monkeypatch, capsys):
    code = re.search(r"## A tour of the Python API\n\n```python\n(.*?)```", README, re.S).group(1)
    monkeypatch.chdir(ROOT)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out
    assert "StepMetrics(" in out and "Margins(" in out


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert "python -m pytest -q" in README and "\npython -m pytest -q\n" in ci


def test_own_actuator_lines_parse():
    """The five lines of "Your own actuator in five lines" are valid eapopt command lines."""
    import shlex

    from eapopt.cli import build_parser

    block = re.search(r"## Your own actuator in five lines\n\n```bash\n(.*?)```", README, re.S).group(1)
    lines = [ln.split("#")[0].strip() for ln in block.strip().splitlines()]
    assert [shlex.split(ln)[1] for ln in lines] == ["fit", "problem", "tune", "compare", "export"]
    parser = build_parser()
    for ln in lines:
        args = parser.parse_args(shlex.split(ln)[1:])
        assert callable(args.run)

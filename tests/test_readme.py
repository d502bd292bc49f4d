import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ci_runs_exactly_the_readme_test_command():
    blocks = re.findall(r"```sh\n(.*?)\n```", (ROOT / "README.md").read_text(), re.S)
    install_run, install_test = blocks[0], blocks[1]
    assert install_run.endswith("stribeck serve")
    assert install_test in (ROOT / ".ci" / "run").read_text().splitlines()

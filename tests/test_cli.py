import subprocess
import sys

from typer.testing import CliRunner

from teleskill import __version__
from teleskill.cli import app


def test_version():
    result = CliRunner().invoke(app, ["--version"])
    assert result.exit_code == 0
    assert __version__ in result.output


def test_help_lists_verbs():
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0
    assert "teleskill" in result.output.lower()


def test_console_script_runs():
    out = subprocess.run([sys.executable, "-m", "teleskill.cli", "--version"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert __version__ in out.stdout

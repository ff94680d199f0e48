"""Rules every `exo` subcommand follows, through the real CLI: an output path that exists is
refused unless --overwrite (one rule, declared with cli.add_output_option), a reader that
closes stdout early ends the command quietly, `exo bag info` rates over each topic's own
span, and broken YAML (file or --set) is told in one line with its line and column."""
import json
import signal
import subprocess
import sys

import pytest

from exo_tools import bag, cli

JOINTS = ["hip", "knee"]
# Every option of the CLI that writes a file or a directory.
OUTPUTS = {("simulate", "--out"), ("simulate", "--csv"), ("simulate", "--plot"),
           ("replay", "--plot"), ("identify", "--out-config"), ("bag recover", "out"),
           ("sweep", "--csv"), ("sweep", "--plot")}


def declared_outputs():
    """(command, flag) of every output declared through cli.add_output_option."""
    found = set()

    def walk(parser, prefix):
        for flag, *_ in parser.get_default("_outputs") or ():
            found.add((prefix, flag))
        for action in parser._actions:
            if action.__class__.__name__ == "_SubParsersAction":
                for name, sub in action.choices.items():
                    walk(sub, f"{prefix} {name}".strip())
    walk(cli.build_parser(), "")
    return found


def test_every_output_option_is_declared_with_the_one_rule():
    assert declared_outputs() == OUTPUTS


def _argv(command, flag, path, tmp_path):
    """A command line whose only output is ``flag`` = ``path``."""
    words = command.split()
    positional = {"replay": [str(tmp_path / "bag")], "identify": [str(tmp_path / "bag")],
                  "bag recover": [str(tmp_path / "broken")],
                  "sweep": ["--out", str(tmp_path / "sweep"), "--vary", "model.pma.f1_n_per_bar=500,600"],
                  }.get(command, [])
    if flag == "out":
        return [*words, *positional, str(path)]
    return [*words, *positional, flag, str(path)]


@pytest.mark.parametrize("command,flag", sorted(OUTPUTS))
def test_an_existing_output_is_refused_and_left_unchanged(command, flag, tmp_path, capsys):
    if flag in ("--out", "out"):
        path = tmp_path / "existing_bag"
        path.mkdir()
        (path / "metadata.yaml").write_text("keep me\n")
        probe = path / "metadata.yaml"
    else:
        suffix = {"--plot": ".png", "--out-config": ".yaml"}.get(flag, ".csv")
        path = probe = tmp_path / f"existing{suffix}"
        path.write_text("keep me\n")
    assert cli.main(_argv(command, flag, path, tmp_path)) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"exo {command.split()[0]}: error: {flag} ") and "--overwrite" in err
    assert len(err.strip().splitlines()) == 1
    assert probe.read_text() == "keep me\n"


def test_simulate_plot_onto_an_existing_png_through_the_installed_command(tmp_path):
    png = tmp_path / "X.png"
    png.write_bytes(b"not really a png")
    args = [sys.executable, "-m", "exo_tools.cli", "simulate", "--duration", "0.2", "--plot", str(png)]
    proc = subprocess.run(args, capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 2 and "already exists" in proc.stderr
    assert png.read_bytes() == b"not really a png"
    proc = subprocess.run(args + ["--overwrite"], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes().startswith(b"\x89PNG")


def test_overwrite_replaces_csv_and_bag(tmp_path, capsys):
    csv, out = tmp_path / "run.csv", tmp_path / "run"
    argv = ["simulate", "--duration", "0.1", "--csv", str(csv), "--out", str(out)]
    assert cli.main(argv) == 0
    first = csv.read_text()
    assert cli.main(argv) == 2
    assert cli.main(argv + ["--overwrite"]) == 0
    assert csv.read_text() == first and (out / "metadata.yaml").is_file()
    capsys.readouterr()


def test_human_output_into_a_closed_pipe_ends_quietly():
    """Like `exo simulate | head -0`: the reader is gone before the output is written."""
    proc = subprocess.Popen([sys.executable, "-m", "exo_tools.cli", "simulate", "--duration", "0.2"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()
    _, err = proc.communicate(timeout=120)
    err = err.decode()
    assert proc.returncode == 0, err
    assert "Traceback" not in err and "Exception ignored" not in err and "BrokenPipe" not in err


def test_ctrl_c_ends_a_command_with_one_line_and_status_130():
    """SIGINT while a command runs (here a long `exo simulate`, once it has said what it
    simulates) is the user's choice: one line, exit status 130, no traceback."""
    proc = subprocess.Popen([sys.executable, "-m", "exo_tools.cli", "simulate", "--duration", "3600"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        while not proc.stderr.readline().startswith("simulating"):
            assert proc.poll() is None, "exo simulate ended before it began"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, err
    assert err.strip() == "exo simulate: interrupted", err


def test_bag_info_rate_is_over_each_topics_own_span(tmp_path, capsys):
    path = tmp_path / "spans"
    t0, dt = 1_700_000_000_000_000_000, 500_000
    with bag.BagWriter(path) as writer:
        writer.add_standard_topics(["/joint_states", "/valve_command"])
        for k in range(2001):     # 1 s at 2 kHz
            t = t0 + k * dt
            writer.write("/joint_states", bag.joint_state_msg(t, JOINTS, (0.0, 0.0), (0.0, 0.0),
                                                              (0.0, 0.0)), t)
        for k in range(51):       # 100 Hz, from 0.5 s to 1.0 s only
            t = t0 + 500_000_000 + k * 10_000_000
            writer.write("/valve_command", bag.valve_command_msg(t, JOINTS, (0.1, -0.1), (4.1, 3.9),
                                                                 (3.9, 4.1)), t)
        t_end = t0 + 3_000_000_000  # the bag runs on for 2 s more (a last sample, 3 s in)
        writer.write("/joint_states", bag.joint_state_msg(t_end, JOINTS, (0.0, 0.0), (0.0, 0.0),
                                                          (0.0, 0.0)), t_end)
    assert cli.main(["bag", "info", str(path), "--json"]) == 0
    topics = json.loads(capsys.readouterr().out)["topics"]
    assert topics["/valve_command"]["rate_hz"] == pytest.approx(100.0)
    assert topics["/valve_command"]["span_s"] == pytest.approx(0.5)
    assert topics["/joint_states"]["rate_hz"] == pytest.approx(2001 / 3.0, rel=1e-6)


def test_broken_yaml_file_is_one_line_with_file_line_and_column(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("model:\n  pma:\n    f1_n_per_bar: [560\n  links: {}\n")
    assert cli.main(["simulate", "--config", str(bad)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert f"{bad}:4:8: invalid YAML" in err    # file:line:column


def test_unparsable_set_value_is_one_line_with_its_column(capsys):
    assert cli.main(["simulate", "--set", "model.pma.f1_n_per_bar=[560, 3"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "model.pma.f1_n_per_bar" in err and "column" in err

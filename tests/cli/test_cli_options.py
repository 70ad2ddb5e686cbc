"""Flags a person gets right: lengths with units and plausible ranges, defaults in every help text,
seeds ≥ 0, `register --reference-scan` (and its deprecated old spelling), one-line errors."""

import argparse
import errno
import warnings

import pytest

from troughscan.cli import build_parser, describe_error, main
from troughscan.cli._options import GATE, STRIP_CENTRE, STRIP_WIDTH, UNCERTAINTY_MM, LengthList
from troughscan.errors import FileFormatError, InputError


@pytest.mark.parametrize(
    "length, text, metres",
    [
        (STRIP_WIDTH, "5cm", 0.05),
        (STRIP_WIDTH, "50mm", 0.05),
        (STRIP_WIDTH, "0.05", 0.05),
        (STRIP_WIDTH, "2 m", 2.0),
        (STRIP_WIDTH, " 4.5 CM ", 0.045),
        (GATE, "0.2", 0.2),
        (GATE, "200mm", 0.2),
        (STRIP_CENTRE, "-100cm", -1.0),
        (UNCERTAINTY_MM, "3.2", 3.2),  # a bare number in the option's own unit (mm)
        (UNCERTAINTY_MM, "0.0032m", 3.2),
    ],
)
def test_a_length_takes_a_unit_suffix(length, text, metres):
    assert length(text) == pytest.approx(metres, rel=1e-12)


@pytest.mark.parametrize(
    "length, text, hint",
    [
        (STRIP_WIDTH, "50", "did you mean 50mm?"),  # the issue's `focus --width 50`
        (STRIP_WIDTH, "50m", "did you mean 50mm?"),
        (GATE, "0.2mm", "did you mean 0.2m?"),
        (GATE, "200", "did you mean 200mm?"),
        (UNCERTAINTY_MM, "3.2m", "did you mean 3.2mm?"),
    ],
)
def test_an_implausible_length_is_refused_with_a_hint(length, text, hint):
    with pytest.raises(argparse.ArgumentTypeError, match="outside the plausible") as e:
        length(text)
    assert str(e.value).endswith(hint)


@pytest.mark.parametrize("text, why", [("5km", "unknown unit"), ("-1", "negative"), ("nan", "expected a length"),
                                       ("1e999", "finite"), ("", "expected a length")])  # fmt: skip
def test_a_malformed_length_is_refused(text, why):
    with pytest.raises(argparse.ArgumentTypeError, match=why):
        STRIP_WIDTH(text)


def test_a_length_list_checks_each_item():
    assert LengthList(STRIP_CENTRE)("5.8,500cm,-1") == pytest.approx((5.8, 5.0, -1.0))
    with pytest.raises(argparse.ArgumentTypeError, match="unknown unit"):
        LengthList(STRIP_CENTRE)("1,2ft")


def _subparsers():
    p = build_parser()
    action = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    return action.choices


def test_every_option_has_help_showing_its_default():
    for name, sp in _subparsers().items():
        fmt = sp._get_formatter()
        for a in sp._actions:
            if isinstance(a, argparse._HelpAction) or a.help == argparse.SUPPRESS:
                continue
            assert a.help, f"{name} {a.option_strings or a.dest}: no help"
            if a.option_strings and a.nargs != 0 and not a.required:
                assert "default" in fmt._get_help_string(a), f"{name} {a.option_strings}: default not shown"
    assert "(default: 5cm)" in _subparsers()["focus"].format_help().replace("\n", " ").replace("  ", "")


def test_focus_width_50_is_refused_at_once(tmp_path, capsys):
    with pytest.raises(SystemExit) as e:
        main(["focus", str(tmp_path / "absent.ply"), "--out", str(tmp_path / "f"), "--width", "50"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--width" in err and "did you mean 50mm?" in err
    assert not any(tmp_path.iterdir())  # nothing read, nothing written


@pytest.mark.parametrize("command", ["simulate", "register", "focus", "demo"])
def test_a_negative_seed_is_refused_by_the_parser(command, tmp_path, capsys):
    argv = {"register": ["c.json"], "focus": ["c.ply"]}.get(command, [])
    with pytest.raises(SystemExit) as e:
        main([command, *argv, "--out", str(tmp_path / "o"), "--seed", "-1"])
    assert e.value.code == 2 and "--seed: must be ≥ 0, got -1" in capsys.readouterr().err


def test_register_reference_is_now_reference_scan(tmp_path, capsys):
    p = build_parser()
    assert p.parse_args(["register", "c.json", "--out", "o", "--reference-scan", "3"]).reference_scan == 3
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert p.parse_args(["register", "c.json", "--out", "o", "--reference", "0"]).reference_scan == 0
    assert [w.category for w in caught] == [DeprecationWarning]
    assert "--reference-scan" not in _subparsers()["inspect"].format_help()
    rc = main(["register", str(tmp_path / "absent.json"), "--out", str(tmp_path / "r"), "--reference", "0"])
    err = capsys.readouterr().err.splitlines()
    assert rc == 2 and len(err) == 2
    assert err[0].startswith("troughscan register: DeprecationWarning:") and "--reference-scan K" in err[0]
    assert err[1] == f"troughscan register: error: no such file ({tmp_path / 'absent.json'})"


def test_config_values_go_through_the_option_parsers(tmp_path, capsys):
    cfg = tmp_path / "study.toml"
    cfg.write_text("[focus]\nwidth = 50\n")
    rc = main(["focus", str(tmp_path / "c.ply"), "--out", str(tmp_path / "f"), "--config", str(cfg)])
    err = capsys.readouterr().err
    assert rc == 2 and "did you mean 50mm?" in err and "(--config)" in err
    assert not (tmp_path / "f").exists()
    # The library keyword of [registration] still names register's --reference-scan.
    cfg.write_text("[registration]\nreference = 0\n")
    p = build_parser()
    args = p.parse_args(["register", "c.json", "--out", "o", "--config", str(cfg)])
    from troughscan.cli import _apply_config

    _apply_config(p, args, ["register", "c.json", "--out", "o", "--config", str(cfg)])
    assert args.reference_scan == 0


def test_errors_read_as_what_and_where():
    p = str(__import__("pathlib").Path("/data/.insp.partial-4242/aligned.ply"))
    assert describe_error(OSError(errno.ENOSPC, "No space left on device", p)) == (
        "No space left on device (/data/insp/aligned.ply)"
    )
    assert describe_error(FileFormatError("scan.ply", "line 3: expected 3 numbers")) == (
        "line 3: expected 3 numbers (scan.ply)"
    )
    args = argparse.Namespace(gate=0.2)
    assert describe_error(InputError("gate", "must be positive"), args) == "must be positive (--gate)"
    assert describe_error(InputError("points", "contains\nNaN"), args) == "contains NaN (points)"
    assert describe_error(KeyError("x")).startswith("internal error: KeyError")

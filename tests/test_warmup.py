"""``vomkit warmup``: the kernel families compile in processes of their own, into the cache."""

from __future__ import annotations

import pytest

from vomkit import warmup
from vomkit.cli import main


def test_families_compile_in_child_processes_and_report_seconds():
    seconds = warmup.warmup(jobs=2, dtypes=("uint8",))
    assert set(seconds) == {f.name for f in warmup.FAMILIES}
    assert all(s > 0 for s in seconds.values())


def test_an_unknown_family_is_refused():
    with pytest.raises(ValueError, match="unknown kernel family"):
        warmup.compile_family("everything")


def test_cli_warmup_and_its_errors(capsys):
    assert main(["warmup", "--dtypes", "uint8", "--jobs", "1"]) == 0
    out = capsys.readouterr().out
    assert "compiling the ray caster" in out and "cached for every later run" in out
    assert main(["warmup", "--dtypes", "int7"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--dtypes" in err[0] and "int7" in err[0]
    assert main(["warmup", "--jobs", "0"]) == 1
    assert "--jobs" in capsys.readouterr().err

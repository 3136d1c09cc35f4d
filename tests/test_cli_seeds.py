"""One ``--seeds`` syntax for every command: bad seeds stop before any mission runs."""

from __future__ import annotations

import pytest

from windward.cli import main


@pytest.mark.parametrize(("args", "fragment"), [
    (["paper", "--seeds", "10"], "at least 2 seeds"),  # the old count syntax: one seed now
    (["paper", "--seeds", "0-2,2"], "seeds repeat"),
    (["paper", "--seeds", "ten"], "not N, A-B"),
    (["compare", "paper", "--seeds", "0,0"], "seeds repeat"),
    (["compare", "paper", "--seeds", "3-1"], "empty"),
    (["sweep", "center-noise", "--seeds", "1,1"], "seeds repeat"),
])
def test_bad_seeds_exit_2_one_line(args, fragment, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([*args, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"windward {args[0]}: error: --seeds: ")
    assert fragment in err[0]
    assert not out.exists()

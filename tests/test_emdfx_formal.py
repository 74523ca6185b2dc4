"""``emdfx formal``: the command prints every property's verdict and the bound, exit 0 on PASS
(the design as it is, no abstraction, at a tiny depth; tests/test_testvectors_formal.py checks
the properties at depth and their failures)."""

from emdfx import cli
from testvectors import formal


def test_formal_command_full_design(tmp_path, capsys):
    keep = tmp_path / "run"
    assert cli.main(["formal", "pixel-emd", "--full", "--depth", "4", "--keep", str(keep)]) == 0
    out = capsys.readouterr().out
    # 3 x 2 beats + the pixelEMD's flush at W = 3, (s+1) W + s + 26 + q = 58 (docs/hardware.md)
    assert "emdfx formal pixel-emd: 3x2, config default, 64 cycles a frame cycle, depth 4 cycles\n" in out
    for name in formal.PROPERTIES:
        assert f"  PASS  {name}: " in out
    assert "PASS: every property holds to 4 cycles (0.1 frame cycles)" in out
    assert (keep / "design.smt2").is_file() and "Status: PASSED" in (keep / "smtbmc.log").read_text()

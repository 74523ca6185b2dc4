"""Tests of ``emdfx formats`` (emdfx/commands/formats.py), run through ``emdfx.cli.main``."""

import pytest

import golden
from emdfx import cli
from fixedpoint import ESTMDConfig, Format, PixelEMDConfig


def run(capsys, *argv):
    code = cli.main(["formats", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def table_rows(text, first_column):
    """Rows of a printed table whose first cell is ``first_column`` (split on whitespace)."""
    return [line.split() for line in text.splitlines() if line.split()[:1] == [first_column]]


def tables(out):
    """(title, stage table, constant table): the three blocks of the output."""
    title, stages, constants, *rest = out.rstrip("\n").split("\n\n")
    assert len(rest) <= 1   # the ESTMD's line-buffer line
    assert stages.splitlines()[0].split()[:2] == ["stage", "format"]
    assert constants.splitlines()[0].split()[:2] == ["constant", "value"]
    return title, stages, constants


def test_pixel_emd_default_table(capsys):
    code, text, err = run(capsys, "pixel-emd")
    assert code == 0 and err == ""
    title, out, const_out = tables(text)
    assert "default config" in title
    cfg = PixelEMDConfig.default()
    for row in cfg.format_rows():
        cells = table_rows(out, row["stage"])
        assert len(cells) == 1, row["stage"]
        cells = cells[0]
        assert cells[1] == row["format"] and cells[2] == str(row["width"])
        assert cells[3] == row["rounding"] and cells[4] == row["overflow"]
        assert f"{row['lsb']:.6g}" in cells
    # the y row: holds [0, 1.99998] (u1.16), reaches [0, 1], LSB 2^-16, and says what it is
    y = " ".join(table_rows(out, "y")[0])
    assert "[0, 1.99998]" in y and "[0, 1]" in y and "1.52588e-05" in y and "products yr yl yd yu" in y
    assert "(constants)" in " ".join(table_rows(out, "taps")[0])
    # constants: value, word and error
    consts = {r["name"]: r for r in cfg.constant_rows()}
    assert len(const_out.splitlines()) == 2 + len(consts)
    assert table_rows(const_out, "t_low")[0][1:4] == ["0.05", "12", "grey"]
    h0 = table_rows(const_out, "H[0]")[0]
    assert h0[1:4] == ["0.3333333333", "21845", "taps"]
    assert float(h0[4]) == pytest.approx(consts["H[0]"]["error"], rel=1e-2)
    a_l = table_rows(const_out, "a_l")[0]
    assert a_l[2] == "64520" and float(a_l[1]) == pytest.approx(consts["a_l"]["value"])
    assert len(table_rows(const_out, "G[10]")) == 1


def test_estmd_default_table(capsys):
    code, text, _ = run(capsys, "estmd")
    assert code == 0
    _, out, const_out = tables(text)
    cfg = ESTMDConfig.default()
    for row in cfg.format_rows():
        assert table_rows(out, row["stage"])[0][1] == row["format"]
    for row in cfg.constant_rows():
        assert table_rows(const_out, row["name"])[0][2] == str(row["word"])


@pytest.mark.parametrize("li_scale, subsample, per_column, parts", [
    # li windows: 2 channels x (5 s - 1) lines x 20 bits (fdsr); retina: 2 lines x receptor word
    (1, 1, 176, "retina_window 16, li_windows 160; li_scale=1: 4 lines per channel"),
    (3, 1, 576, "retina_window 16, li_windows 560; li_scale=3: 14 lines per channel"),
    (2, 2, 390, "receptor_sampling 10, retina_window 20, li_windows 360; li_scale=2: 9 lines per channel"),
])
def test_estmd_line_buffer_cost(capsys, tmp_path, li_scale, subsample, per_column, parts):
    path = tmp_path / "s.toml"
    ESTMDConfig.default(golden.ESTMDParams(li_scale=li_scale, subsample=subsample)).to_toml(path)
    code, text, _ = run(capsys, "estmd", "--config", str(path))
    assert code == 0
    last = text.rstrip("\n").split("\n\n")[-1]
    assert last == (f"line buffers (hardware): {per_column} bits per receptor column ({parts}), times "
                    f"width // subsample (subsample={subsample}) for a frame")
    code, text, _ = run(capsys, "pixel-emd")
    assert "line buffers" not in text


def test_config_file_is_used(capsys, tmp_path):
    cfg = PixelEMDConfig(golden.PixelEMDParams.streaming(tl=0.2, h_len=3),
                         {"y": Format(False, 1, 12, "half_even", "wrap")})
    path = tmp_path / "cfg.toml"
    cfg.to_toml(path)
    code, text, _ = run(capsys, "pixel-emd", "--config", str(path))
    assert code == 0
    title, out, const_out = tables(text)
    assert f"config {path}" in title
    assert table_rows(out, "y")[0][1:5] == ["u1.12", "13", "half_even", "wrap"]
    assert table_rows(const_out, "t_low")[0][1:3] == ["0.2", "51"]
    assert len(table_rows(const_out, "H[2]")) == 1 and table_rows(const_out, "H[3]") == []


@pytest.mark.parametrize("text, message", [
    ("[formats.y]\nsigned = false\nint_bits = 0\nfrac_bits = 8\n", "stage 'y'"),
    ("this is not toml", "not valid TOML"),
    ('pipeline = "estmd"\n', "not 'pixel-emd'"),
])
def test_bad_config_exits_2_with_one_line(capsys, tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    code, out, err = run(capsys, "pixel-emd", "--config", str(path))
    assert code == 2 and out == ""
    assert err.startswith("emdfx formats: error:") and message in err and err.count("\n") == 1


def test_missing_config_exits_2(capsys, tmp_path):
    code, _, err = run(capsys, "estmd", "--config", str(tmp_path / "missing.toml"))
    assert code == 2 and "missing.toml: no such file" in err


def test_help_and_bad_pipeline(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["formats", "--help"])
    assert exc.value.code == 0
    assert "quantised constant" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        cli.main(["formats", "hdl"])
    assert exc.value.code == 2

"""emdfx verify: exit 0 on a good folder, 1 naming the file on any difference."""

import json

from emdfx.cli import main
from testvectors import stimuli, vectors


def test_verify_command(tmp_path, capsys):
    out = tmp_path / "v"
    vectors.write_vectors(out, "estmd", stimuli.make("small_target", T=2, H=6, W=8).frames)
    assert main(["verify", str(out)]) == 0
    assert "ok" in capsys.readouterr().out
    path = out / "stimulus.mif"
    path.write_text(path.read_text().replace("CONTENT BEGIN", "CONTENT  BEGIN"))
    assert main(["verify", str(out)]) == 1
    text = capsys.readouterr().out
    assert "stimulus.mif" in text and "FAIL" in text
    (out / "manifest.json").write_text(json.dumps({"files": {}}))
    assert main(["verify", str(out)]) == 1
    assert main(["verify", str(tmp_path / "nothing")]) == 1

"""Stage ``map``: the lake as a PNG and as its rows."""

from ffrepro.stages import map as map_stage


def test_the_map_stage_prints_the_rows_and_the_share_of_holes(tmp_path, capsys):
    desc = ["SFF", "FHF", "FFG"]  # one hole in nine cells
    path = map_stage.run(desc, "tiny", tmp_path)
    assert path == tmp_path / "map.png" and path.read_bytes().startswith(b"\x89PNG")
    printed = capsys.readouterr().out.splitlines()
    assert printed == [*desc, f"3 x 3 lake, 11.1% holes; picture: {path}"]

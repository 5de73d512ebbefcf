"""``stage=map`` (:func:`ffrepro.__main__._draw_map`): the lake as a PNG and as its rows."""

from types import SimpleNamespace

from omegaconf import OmegaConf

import ffrepro.__main__ as cli


def test_stage_map_prints_the_rows_and_the_share_of_holes(tmp_path, capsys, monkeypatch):
    desc = ["SFF", "FHF", "FFG"]  # one hole in nine cells
    run = SimpleNamespace(runtime=SimpleNamespace(output_dir=str(tmp_path)))
    monkeypatch.setattr(cli, "HydraConfig", SimpleNamespace(get=lambda: run))
    monkeypatch.setattr("ffrepro.lake_map.lake_map", lambda cfg: desc)
    cli._draw_map(OmegaConf.create({"env": {"map": "maps/tiny.txt", "generator": {"seed": 0}}}))
    path = tmp_path / "map.png"
    assert path.read_bytes().startswith(b"\x89PNG")
    printed = capsys.readouterr().out.splitlines()
    assert printed == [*desc, f"3 x 3 lake, 11.1% holes; picture: {path}"]

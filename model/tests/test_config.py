from pathlib import Path

import pytest

from bevloc_model.config import ConfigError, load_model_config, load_train_config, parse_overrides

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_shipped_configs_load() -> None:
    for name in ("edge", "paper", "tiny"):
        cfg = load_model_config(CONFIGS / f"{name}.toml")
        assert cfg.name == name
    for name in ("train_edge", "train_dev"):
        t, m = load_train_config(CONFIGS / f"{name}.toml")
        assert m.name == "edge" and t.optim.lr == 5e-4 and t.optim.batch_size == 16


def test_grids(edge_cfg, paper_cfg) -> None:
    assert (edge_cfg.bev.rows, edge_cfg.bev.cols) == (120, 60)
    assert (paper_cfg.bev.rows, paper_cfg.bev.cols) == (400, 200)
    assert (edge_cfg.topview.rows, edge_cfg.topview.cols) == (64, 64)


def test_unknown_key_names_key_and_file(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('name = "x"\n[transformer]\npe_in_vlaue = false\n')
    with pytest.raises(ConfigError) as e:
        load_model_config(p)
    assert "pe_in_vlaue" in str(e.value) and str(p) in str(e.value)


def test_unknown_top_level_key_in_train_config(tmp_path: Path) -> None:
    p = tmp_path / "train.toml"
    p.write_text(f'model_config = "{CONFIGS / "edge.toml"}"\nlearning_rate = 1.0\n')
    with pytest.raises(ConfigError, match="learning_rate"):
        load_train_config(p)


def test_wrong_type(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text('[trunk]\nout_channels = "wide"\n')
    with pytest.raises(ConfigError, match="trunk.out_channels"):
        load_model_config(p)


def test_bad_grid(tmp_path: Path) -> None:
    p = tmp_path / "bad.toml"
    p.write_text("[bev]\ncell_m = 0.7\n")
    with pytest.raises(ConfigError, match="bev"):
        load_model_config(p)


def test_overrides() -> None:
    cfg = load_model_config(CONFIGS / "edge.toml", parse_overrides(["transformer.pe_in_value=false",
                                                                     "transformer.encoder=false", "bev.cell_m=0.25"]))
    assert not cfg.transformer.pe_in_value and not cfg.transformer.encoder and cfg.bev.rows == 240
    with pytest.raises(ConfigError, match="nonsense"):
        load_model_config(CONFIGS / "edge.toml", parse_overrides(["transformer.nonsense=1"]))

from __future__ import annotations

import subprocess
import sys
import textwrap

import pytest

from bikc.errors import PluginError
from bikc.plugins import load_plugins
from bikc.registry import HEADS

PLUGIN = '''
from dataclasses import dataclass
from bikc.registry import HEADS
from bikc.models.heads.regression import RegressionHead

@dataclass
class Cfg:
    gain: float = 2.0

@HEADS.register("{name}", config=Cfg)
class H(RegressionHead):
    def __init__(self, cfg, net, sample_shape, cond_dim, total_steps):
        super().__init__(type("C", (), {{"clip_sample": True}})(), net, sample_shape, cond_dim, total_steps)
        self.gain = cfg.gain
'''


def write(path, text):
    path.write_text(textwrap.dedent(text))
    return path


def test_plugin_file_is_loaded_and_underscore_files_skipped(tmp_path, clean_registries):
    write(tmp_path / "my_head.py", PLUGIN.format(name="tmp_head"))
    write(tmp_path / "_helper.py", "raise RuntimeError('must never be imported')\n")
    loaded = load_plugins([tmp_path], entry_points=False)
    assert loaded == ["bikc_plugins.my_head"]
    assert "tmp_head" in HEADS
    assert HEADS.get("tmp_head").module == "bikc_plugins.my_head"
    # Loading again is idempotent (no duplicate-registration error).
    load_plugins([tmp_path], entry_points=False)


def test_broken_plugin_file_names_the_file(tmp_path, clean_registries):
    bad = write(tmp_path / "broken.py", "import not_a_module_anywhere_xyz\n")
    with pytest.raises(PluginError) as err:
        load_plugins([tmp_path], entry_points=False)
    assert str(bad.resolve()) in str(err.value)
    assert "ModuleNotFoundError" in str(err.value)


def test_plugin_without_a_dataclass_config_names_the_file(tmp_path, clean_registries):
    bad = write(tmp_path / "nodc.py", """
        from bikc.registry import HEADS

        @HEADS.register("nodc_head", config=dict)
        class NoDataclass:
            pass
    """)
    with pytest.raises(PluginError) as err:
        load_plugins([tmp_path], entry_points=False)
    msg = str(err.value)
    assert "nodc.py" in msg and "has no dataclass config" in msg and "nodc_head" in msg
    assert str(bad.resolve()) in msg


def test_plugin_registering_a_taken_name_names_both(tmp_path, clean_registries):
    write(tmp_path / "clash.py", PLUGIN.format(name="consistency"))
    with pytest.raises(PluginError) as err:
        load_plugins([tmp_path], entry_points=False)
    msg = str(err.value)
    assert "clash.py" in msg and "registered twice" in msg and "bikc.models.heads.consistency" in msg


def test_module_listed_in_config(tmp_path, clean_registries, monkeypatch):
    write(tmp_path / "extra_heads_mod.py", PLUGIN.format(name="mod_head"))
    monkeypatch.syspath_prepend(str(tmp_path))
    load_plugins([], modules=["extra_heads_mod"], entry_points=False)
    assert "mod_head" in HEADS
    with pytest.raises(PluginError, match="plugin module 'no_such_mod_xyz'"):
        load_plugins([], modules=["no_such_mod_xyz"], entry_points=False)
    sys.modules.pop("extra_heads_mod", None)


def _fake_distribution(root, module_name, ep_name, target):
    dist = root / "fake_bikc_ext-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: fake-bikc-ext\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(f"[bikc.plugins]\n{ep_name} = {target}\n")


def test_entry_point_is_discovered(tmp_path, clean_registries, monkeypatch):
    write(tmp_path / "fake_ext_heads.py", PLUGIN.format(name="ep_head"))
    _fake_distribution(tmp_path, "fake_ext_heads", "fake", "fake_ext_heads")
    monkeypatch.syspath_prepend(str(tmp_path))
    load_plugins([], entry_points=True)
    assert "ep_head" in HEADS
    sys.modules.pop("fake_ext_heads", None)


def test_broken_entry_point_names_it(tmp_path, clean_registries, monkeypatch):
    _fake_distribution(tmp_path, "x", "busted", "no_such_ep_module_xyz")
    monkeypatch.syspath_prepend(str(tmp_path))
    with pytest.raises(PluginError) as err:
        load_plugins([], entry_points=True)
    assert "entry point 'busted = no_such_ep_module_xyz'" in str(err.value)


def test_import_bikc_loads_no_plugins(repo):
    code = (
        "import sys, bikc, bikc.config, bikc.registry as r;"
        "assert not any(m.startswith('bikc_plugins') for m in sys.modules), 'plugin loaded';"
        "assert len(r.HEADS) == 0, r.HEADS;"
        "print('clean')"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=repo, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "clean" in out.stdout


def test_a_configured_plugin_folder_that_does_not_exist_is_an_error(tmp_path, clean_registries):
    with pytest.raises(PluginError, match="no_such_folder.*does not exist"):
        load_plugins([tmp_path / "no_such_folder"], entry_points=False)

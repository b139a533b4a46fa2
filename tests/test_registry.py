from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from bikc.errors import ConfigError, RegistryError
from bikc.registry import Registry, describe


@dataclass
class WidgetConfig:
    size: int = 3
    scale: float = 1.0
    tags: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.size < 0:
            raise ValueError(f"size must be >= 0, got {self.size}")


@dataclass
class NeedsConfig:
    depth: int  # required


def make_registry() -> Registry:
    reg = Registry("widget")

    @reg.register("square", config=WidgetConfig)
    class Square:
        def __init__(self, cfg: WidgetConfig, color: str = "red") -> None:
            self.cfg, self.color = cfg, color

    @reg.register("circle")
    class Circle:
        @dataclass
        class Config:
            radius: float = 1.0

        def __init__(self, cfg) -> None:
            self.cfg = cfg

    return reg


def test_register_returns_class_and_build_validates():
    reg = make_registry()
    obj = reg.build({"name": "square", "size": 5, "tags": ["a"]}, color="blue")
    assert type(obj).__name__ == "Square"
    assert obj.cfg == WidgetConfig(size=5, scale=1.0, tags=["a"])
    assert obj.color == "blue"  # runtime arguments pass through
    assert reg.build("circle").cfg.radius == 1.0  # a bare name takes the defaults
    assert reg.names() == ["circle", "square"]


def test_decorator_returns_the_class_itself():
    reg = Registry("widget")

    class Thing:
        Config = WidgetConfig

    assert reg.register("thing")(Thing) is Thing


def test_unknown_name_lists_known_and_hints():
    reg = make_registry()
    with pytest.raises(RegistryError) as err:
        reg.build({"name": "sqare"})
    msg = str(err.value)
    assert "unknown widget 'sqare'" in msg
    assert "did you mean 'square'" in msg
    assert "circle, square" in msg


def test_unknown_name_without_close_match_has_no_hint():
    with pytest.raises(RegistryError) as err:
        make_registry().get("zzzzzz")
    assert "did you mean" not in str(err.value)
    assert "known widgets: circle, square" in str(err.value)


def test_duplicate_registration_names_both_modules():
    reg = make_registry()

    class Impostor:
        Config = WidgetConfig

    Impostor.__module__ = "somewhere.else"
    with pytest.raises(RegistryError) as err:
        reg.register("square")(Impostor)
    msg = str(err.value)
    assert "registered twice" in msg
    assert "tests.test_registry" in msg or "test_registry" in msg
    assert "somewhere.else" in msg


def test_typo_in_key_suggests_the_field():
    with pytest.raises(ConfigError) as err:
        make_registry().build({"name": "square", "sise": 2}, where="model.widget")
    msg = str(err.value)
    assert "unknown key 'model.widget.sise'" in msg
    assert "widget 'square'" in msg
    assert "did you mean 'size'" in msg
    assert "size, scale, tags" in msg


def test_wrong_type_names_key_and_expected_type():
    with pytest.raises(ConfigError) as err:
        make_registry().build({"name": "square", "size": "big"}, where="w")
    msg = str(err.value)
    assert "'w.size'" in msg and "expected int" in msg and "'big'" in msg


def test_cross_field_check_in_post_init_is_a_config_error():
    with pytest.raises(ConfigError, match="size must be >= 0"):
        make_registry().build({"name": "square", "size": -1})


def test_required_field_missing():
    reg = Registry("gizmo")

    @reg.register("deep", config=NeedsConfig)
    class Deep:
        def __init__(self, cfg) -> None:
            self.cfg = cfg

    with pytest.raises(ConfigError, match="required setting 'gizmo.depth' missing"):
        reg.build({"name": "deep"})
    assert reg.build({"name": "deep", "depth": 2}).cfg.depth == 2


def test_missing_dataclass_config_is_refused():
    reg = Registry("widget")
    with pytest.raises(RegistryError, match="has no dataclass config"):

        @reg.register("bare")
        class Bare:
            pass

    with pytest.raises(RegistryError, match="has no dataclass config"):
        reg.register("notdc", config=dict)(type("NotDC", (), {}))


def test_node_without_name():
    with pytest.raises(ConfigError, match="needs a 'name' key"):
        make_registry().build({"size": 1}, where="x")


def test_describe_lists_fields_and_defaults():
    text = describe({"widgets": make_registry()})
    assert "square" in text and "size: int = 3" in text and "radius: float = 1.0" in text


def test_builtin_heads_are_registered():
    import bikc.builtins  # noqa: F401
    from bikc.registry import HEADS, NETWORKS

    assert {"consistency", "ddpm", "regression"} <= set(HEADS.names())
    assert "mlp" in NETWORKS

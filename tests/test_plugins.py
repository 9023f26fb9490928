"""Plugin discovery: good plugins load, a broken one is reported by name while the others load, hooks are checked.

Plugins here are fake installed distributions (a ``.dist-info`` with ``lvspc`` entry points, written by the
``fake_dist`` fixture), so discovery goes through ``importlib.metadata`` exactly as for a pip-installed one.
"""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from lvspc_core import hookimpl
from lvspc_core.contracts.registry import LookupFailed, PluginLoadError, Provider, load_plugins
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.testing.toys import ToyPlugin, toy_env_spec, toy_model, toy_renderer_spec

GOOD = """
from lvspc_core.testing.toys import ToyPlugin
plugin = ToyPlugin()
"""

RAISES_ON_IMPORT = """
raise ImportError("needs a simulator that is not installed")
"""

MISSPELT = """
from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_model

@hookimpl
def lvspc_register_model():  # the hook is lvspc_register_models
    return [toy_model()]
"""

WRONG_TYPE = """
from lvspc_core import hookimpl

@hookimpl
def lvspc_register_envs():
    return ["tether"]
"""

ANOTHER_MODEL = """
import dataclasses
from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_model

@hookimpl
def lvspc_register_models():
    return [dataclasses.replace(toy_model(), name="second_model")]
"""


def test_good_plugin_is_discovered_with_its_distribution(fake_dist) -> None:
    dist = fake_dist("lvspc-toy", "1.2.3", {"toy": "good_plugin:plugin"}, {"good_plugin": GOOD})
    registry = load_plugins(entry_points=dist.entry_points, strict=False)
    assert registry.failures == []
    assert {k: registry.names(k) for k in registry.components} == {
        "model": ["toy_integrator"],
        "renderer": ["toy_dot"],
        "env": ["toy_track-v0"],
        "cost": ["toy_track-v0/toy_integrator"],
        "baseline": [],
    }
    provider = registry.get("model", "toy_integrator").provider
    assert (provider.plugin, provider.distribution, provider.version) == ("toy", "lvspc-toy", "1.2.3")
    assert provider.entry_point == "toy = good_plugin:plugin"
    assert registry.versions() == {"lvspc-toy": "1.2.3"}


def test_broken_plugin_is_reported_by_name_while_others_load(fake_dist) -> None:
    good = fake_dist("lvspc-toy", "1.0", {"toy": "good_plugin:plugin"}, {"good_plugin": GOOD})
    bad = fake_dist("lvspc-broken", "0.4", {"broken": "broken_plugin"}, {"broken_plugin": RAISES_ON_IMPORT})
    registry = load_plugins(entry_points=[*bad.entry_points, *good.entry_points], strict=False)
    assert registry.names("model") == ["toy_integrator"]
    [failure] = registry.failures
    assert (failure.provider.plugin, failure.provider.distribution, failure.provider.version) == ("broken", "lvspc-broken", "0.4")
    assert "ImportError" in failure.error and "simulator" in failure.error
    assert "lvspc-broken 0.4" in failure.describe() and "broken" in failure.describe()
    assert "Traceback" in failure.details


def test_strict_mode_raises_on_the_first_failure_naming_the_plugin(fake_dist, monkeypatch) -> None:
    bad = fake_dist("lvspc-broken", "0.4", {"broken": "broken_plugin"}, {"broken_plugin": RAISES_ON_IMPORT})
    with pytest.raises(PluginLoadError, match="lvspc-broken 0.4"):
        load_plugins(entry_points=bad.entry_points, strict=True)
    monkeypatch.setenv("LVSPC_STRICT_PLUGINS", "1")
    with pytest.raises(PluginLoadError, match="broken"):
        load_plugins(entry_points=bad.entry_points)
    monkeypatch.setenv("LVSPC_STRICT_PLUGINS", "0")
    assert len(load_plugins(entry_points=bad.entry_points).failures) == 1


def test_misspelt_hook_is_an_error_not_silence(fake_dist) -> None:
    dist = fake_dist("lvspc-typo", "0.1", {"typo": "typo_plugin"}, {"typo_plugin": MISSPELT})
    registry = load_plugins(entry_points=dist.entry_points, strict=False)
    [failure] = registry.failures
    assert failure.provider.distribution == "lvspc-typo"
    assert "lvspc_register_model" in failure.error
    assert registry.names("model") == []
    assert registry.manager.get_plugins() == set()  # nothing half-registered is left behind


def test_hook_returning_a_non_spec_names_plugin_hook_and_type(fake_dist) -> None:
    dist = fake_dist("lvspc-wrong", "0.1", {"wrong": "wrong_plugin"}, {"wrong_plugin": WRONG_TYPE})
    [failure] = load_plugins(entry_points=dist.entry_points, strict=False).failures
    assert failure.hook == "lvspc_register_envs"
    assert "lvspc_register_envs" in failure.error and "returned a str" in failure.error and "EnvSpec" in failure.error
    assert failure.describe().startswith("plugin 'wrong' from lvspc-wrong 0.1 (entry point 'wrong = wrong_plugin')")


def test_duplicate_component_names_are_refused_naming_the_first_provider(fake_dist) -> None:
    one = fake_dist("lvspc-one", "1.0", {"one": "good_plugin:plugin"}, {"good_plugin": GOOD})
    two = fake_dist("lvspc-two", "2.0", {"two": "second_plugin:plugin"}, {"second_plugin": GOOD})
    registry = load_plugins(entry_points=[*one.entry_points, *two.entry_points], strict=False)
    assert [f.hook for f in registry.failures] == [
        "lvspc_register_models", "lvspc_register_renderers", "lvspc_register_envs", "lvspc_register_costs"
    ]
    assert all(f.provider.plugin == "two" and "lvspc-one 1.0" in f.error for f in registry.failures)
    assert "'toy_track-v0' is already provided by lvspc-one 1.0" in registry.failures[2].error
    with pytest.raises(LookupFailed, match="'toy_integrator' is provided by both lvspc-one 1.0 and lvspc-two 2.0; choose one with LVSPC_PREFER"):
        registry.get("model", "toy_integrator")  # never the first one found, silently


@pytest.mark.parametrize("chosen", ["lvspc-one", "lvspc-two"])
def test_a_name_two_distributions_provide_is_used_once_one_is_chosen(fake_dist, monkeypatch: pytest.MonkeyPatch, chosen: str) -> None:
    one = fake_dist("lvspc-one", "1.0", {"same": "good_plugin:plugin"}, {"good_plugin": GOOD})
    two = fake_dist("lvspc-two", "2.0", {"same": "second_plugin:plugin"}, {"second_plugin": GOOD})  # one entry-point name too
    monkeypatch.setenv("LVSPC_PREFER", f"toy_integrator={chosen}")
    registry = load_plugins(entry_points=[*one.entry_points, *two.entry_points], strict=False)
    assert registry.get("model", "toy_integrator").provider.distribution == chosen
    assert [f.hook for f in registry.failures] == ["lvspc_register_renderers", "lvspc_register_envs", "lvspc_register_costs"]
    with pytest.raises(LookupFailed, match="'toy_track-v0' is provided by both lvspc-one 1.0 and lvspc-two 2.0"):
        registry.pairing("toy_integrator", "toy_track")
    names = ["toy_integrator", "toy_dot", "toy_track-v0", "toy_track-v0/toy_integrator"]
    monkeypatch.setenv("LVSPC_PREFER", ",".join(f"{n}={chosen}" for n in names))
    registry = load_plugins(entry_points=[*one.entry_points, *two.entry_points], strict=False)
    pairing = registry.pairing("toy_integrator", "toy_track")  # every part from the chosen distribution
    assert pairing.renderer is registry.renderer("toy_dot") and pairing.model is registry.model("toy_integrator")
    assert pairing.env is registry.env("toy_track") and pairing.cost is registry.cost("toy_track", "toy_integrator")
    assert all(p.startswith(f"{chosen} ") for p in pairing.providers.values()) and registry.failures == []


#: One good hook, one returning a wrong type, one building an invalid spec: only the good one registers.
PARTLY_BROKEN = """
import dataclasses
from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_env_spec, toy_model, toy_renderer_spec

@hookimpl
def lvspc_register_models():
    return [toy_model()]

@hookimpl
def lvspc_register_renderers():
    return {"toy_dot": toy_renderer_spec()}

@hookimpl
def lvspc_register_envs():
    return [dataclasses.replace(toy_env_spec(), max_steps=0)]
"""


def test_a_bad_hook_drops_its_own_components_only(fake_dist) -> None:
    dist = fake_dist("lvspc-partly", "0.3", {"partly": "partly_plugin"}, {"partly_plugin": PARTLY_BROKEN})
    registry = load_plugins(entry_points=dist.entry_points, strict=False)
    assert registry.names("model") == ["toy_integrator"]
    assert registry.names("renderer") == [] and registry.names("env") == []
    renderers, envs = registry.failures
    for failure, hook in ((renderers, "lvspc_register_renderers"), (envs, "lvspc_register_envs")):
        assert failure.hook == hook and hook in failure.error and "Traceback" in failure.details
        provider = failure.provider
        assert (provider.distribution, provider.version, provider.entry_point) == ("lvspc-partly", "0.3", "partly = partly_plugin")
    assert "must return a list of RendererSpec, got dict" in renderers.error
    assert envs.error == "hook lvspc_register_envs built an invalid spec: EnvSpec 'toy_track': max_steps must be > 0"
    assert f"the components of {envs.hook} were not registered" in envs.describe()
    with pytest.raises(LookupFailed, match="(?s)no env named 'toy_track'.*Plugins that failed to load.*lvspc-partly 0.3"):
        registry.env("toy_track")
    with pytest.raises(PluginLoadError, match="lvspc-partly 0.3 .*lvspc_register_renderers"):
        load_plugins(entry_points=dist.entry_points, strict=True)


def test_a_plugin_may_provide_only_some_hooks(fake_dist) -> None:
    dist = fake_dist("lvspc-extra", "0.1", {"extra": "extra_model"}, {"extra_model": ANOTHER_MODEL})
    registry = load_plugins(entry_points=dist.entry_points, strict=True)
    assert registry.names("model") == ["second_model"] and registry.names("env") == []


def test_extra_plugin_objects_are_registered_like_entry_points() -> None:
    registry = load_plugins(entry_points=[], extra=[(ToyPlugin(), Provider("toy", "toy-dist", "0", "toy"))])
    assert registry.pairing("toy_integrator", "toy_track").renderer.name == "toy_dot"

    class Misspelt:
        @hookimpl
        def lvspc_register_costz(self):
            return []

    with pytest.raises(PluginLoadError, match="plugin 'm': unknown hook 'lvspc_register_costz'"):
        load_plugins(entry_points=[], extra=[(Misspelt(), Provider("m", "m", "0", "m"))])


def test_lookup_failures_suggest_the_closest_name_and_list_what_is_installed(toy_registry) -> None:
    with pytest.raises(LookupFailed) as err:
        toy_registry.model("toy_integratr")
    message = str(err.value)
    assert "Did you mean toy_integrator?" in message and "toy-dist" in message
    with pytest.raises(LookupFailed, match="no env named 'tether' is installed.\nInstalled envs:\n  toy_track-v0 "):
        toy_registry.env("tether")


class _Versions:
    """toy_track in versions 0 and 2 (a task that changed twice), with a cost for each (β_max 0 and 2), and a
    second cost, ``other``, for version 0 only."""

    @hookimpl
    def lvspc_register_envs(self):
        return [dataclasses.replace(toy_env_spec(), version=v, description=f"task {v}") for v in (2, 0)]

    @hookimpl
    def lvspc_register_costs(self):
        from lvspc_core.testing.toys import toy_cost_spec

        each = [dataclasses.replace(toy_cost_spec(), env_version=v, beta_max=float(v)) for v in (2, 0)]
        return [*each, dataclasses.replace(toy_cost_spec(), name="other")]


def _versions_registry():
    class Rest(ToyPlugin):
        lvspc_register_envs = lvspc_register_costs = None

    return load_plugins(entry_points=[], extra=[(Rest(), Provider("rest", "rest", "0", "rest")), (_Versions(), Provider("v", "lvspc-v", "3.1", "v"))], strict=True)


def test_a_bare_env_name_means_the_latest_version_and_an_id_names_one_exactly() -> None:
    registry = _versions_registry()
    assert registry.names("env") == ["toy_track-v0", "toy_track-v2"]
    assert (registry.env("toy_track").id, registry.env("toy_track").description) == ("toy_track-v2", "task 2")
    assert (registry.env("toy_track-v0").version, registry.env("toy_track-v0").description) == (0, "task 0")
    assert registry.pairing("toy_integrator", "toy_track-v0").env.id == "toy_track-v0"
    assert registry.pairing("toy_integrator", "toy_track").env.id == "toy_track-v2"
    assert registry.cost("toy_track-v0", "toy_integrator").id == "toy_track-v0/toy_integrator"


def test_costs_are_filed_under_their_env_version_and_a_bare_env_means_the_latest() -> None:
    registry = _versions_registry()
    assert registry.names("cost") == ["toy_track-v0/other", "toy_track-v0/toy_integrator", "toy_track-v2/toy_integrator"]
    assert registry.cost("toy_track", "toy_integrator").beta_max == 2.0
    assert registry.cost("toy_track-v0", "toy_integrator").beta_max == 0.0
    assert registry.get("cost", "toy_track/toy_integrator").key == "toy_track-v2/toy_integrator"
    assert registry.get("cost", "toy_track-v0/toy_integrator").key == "toy_track-v0/toy_integrator"
    assert registry.pairing("toy_integrator", "toy_track-v0", cost="other").cost.id == "toy_track-v0/other"


def test_an_unknown_cost_is_refused_in_one_line_that_lists_the_env_versions_costs() -> None:
    registry = _versions_registry()
    with pytest.raises(LookupFailed) as err:
        registry.pairing("toy_integrator", "toy_track-v0", cost="paper")
    assert str(err.value) == (
        "no cost named 'toy_track/paper' is installed for env toy_track-v0 and model 'toy_integrator'; "
        "its costs: other, toy_integrator (choose one with --cost NAME)"
    )
    with pytest.raises(LookupFailed, match="for env toy_track-v2 .*its costs: toy_integrator "):
        registry.pairing("toy_integrator", "toy_track", cost="other")  # "other" serves version 0 only


def test_a_run_records_the_env_id_it_resolved(tmp_path) -> None:
    """A bare --env runs the latest version, and the run directory says which (old runs named bare envs)."""
    import json

    from _toy_run import toy_config

    from lvspc_core.harness.runner import run

    run(toy_config(tmp_path / "cache", episodes=1, env="toy_track"), tmp_path / "run", _versions_registry(), progress=False)
    assert json.loads((tmp_path / "run" / "plugins.json").read_text())["env"] == "toy_track-v2"
    assert json.loads((tmp_path / "run" / "plugins.json").read_text())["cost"] == "toy_track-v2/toy_integrator"
    assert json.loads((tmp_path / "run" / "config.json").read_text())["env"] == "toy_track"


def test_env_lookup_errors_list_the_installed_versions_and_suggest_a_name() -> None:
    registry = _versions_registry()
    with pytest.raises(LookupFailed) as err:
        registry.env("toy_track-v1")
    first = str(err.value).splitlines()[0]
    assert first == (
        "no env named 'toy_track-v1' is installed. Installed versions of toy_track: toy_track-v0, toy_track-v2 "
        "(a bare 'toy_track' means the latest)."
    )
    with pytest.raises(LookupFailed, match="Did you mean toy_track\\?"):
        registry.env("toy_trak")
    with pytest.raises(LookupFailed, match="Did you mean toy_track\\?"):
        registry.env("toy_trak-v2")


#: An env whose factory is named by a string: the env module is imported when the env is built, not before.
LAZY_ENV = """
import dataclasses
from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_env_spec

@hookimpl
def lvspc_register_envs():
    base = toy_env_spec()
    return [
        dataclasses.replace(base, factory="lazy_env_module:make"),
        dataclasses.replace(base, name="missing", factory="lazy_missing_module:make"),
    ]
"""

LAZY_ENV_MODULE = """
from lvspc_core.testing.toys import ToyTrackEnv

def make():
    return ToyTrackEnv()
"""


def test_string_factories_are_imported_on_first_use_and_name_the_plugin_when_they_cannot_be(fake_dist) -> None:
    from lvspc_core.contracts.specs import FactoryImportError

    dist = fake_dist("lvspc-lazy", "0.2", {"lazy": "lazy_plugin"}, {"lazy_plugin": LAZY_ENV, "lazy_env_module": LAZY_ENV_MODULE})
    registry = load_plugins(entry_points=dist.entry_points, strict=True)
    assert "lazy_env_module" not in sys.modules
    env = registry.env("toy_track").factory()
    assert "lazy_env_module" in sys.modules and type(env).__name__ == "ToyTrackEnv"
    assert env.reset(seed=0)[0].shape == toy_env_spec().image_spec.shape
    with pytest.raises(FactoryImportError) as err:
        registry.env("missing").factory()
    assert str(err.value) == (
        "plugin 'lazy' from lvspc-lazy 0.2 (entry point 'lazy = lazy_plugin'): factory 'lazy_missing_module:make' "
        "could not be imported: ModuleNotFoundError: No module named 'lazy_missing_module'"
    )
    assert isinstance(err.value, ImportError)


def test_a_string_factory_must_name_module_and_attribute() -> None:
    from lvspc_core.contracts.specs import SpecError

    with pytest.raises(SpecError, match="'lazy_env_module.make': a factory given as a string must read 'package.module:attribute'"):
        dataclasses.replace(toy_env_spec(), factory="lazy_env_module.make")


def test_renderer_for_matches_camera_and_image_spec(toy_registry) -> None:
    assert toy_registry.renderer_for("toy_integrator", "toy_track").name == "toy_dot"

    class OtherCamera:
        @hookimpl
        def lvspc_register_envs(self):
            return [dataclasses.replace(toy_env_spec(), name="side_view", camera="side")]

        @hookimpl
        def lvspc_register_renderers(self):
            big = ImageSpec(height=32, width=32)
            return [dataclasses.replace(toy_renderer_spec(), name="toy_dot_big", image_spec=big)]

    registry = load_plugins(
        entry_points=[],
        extra=[(ToyPlugin(), Provider("toy", "t", "0", "t")), (OtherCamera(), Provider("other", "o", "0", "o"))],
    )
    with pytest.raises(LookupFailed, match="no renderer of model 'toy_integrator' matches env 'side_view'"):
        registry.renderer_for("toy_integrator", "side_view")
    with pytest.raises(LookupFailed, match="no renderer of model"):
        registry.pairing("toy_integrator", "side_view")
    with pytest.raises(LookupFailed, match="no cost named 'side_view/toy_integrator'"):
        registry.cost("side_view", "toy_integrator")


def test_pairing_refuses_mismatched_control_sizes() -> None:
    class TwoControls:
        @hookimpl
        def lvspc_register_models(self):
            m = toy_model()
            return [dataclasses.replace(m, control_names=("a", "b"), control_lower=(-1, -1), control_upper=(1, 1))]

    class Env:
        @hookimpl
        def lvspc_register_envs(self):
            return [toy_env_spec()]

        @hookimpl
        def lvspc_register_renderers(self):
            return [toy_renderer_spec()]

        @hookimpl
        def lvspc_register_costs(self):
            from lvspc_core.testing.toys import toy_cost_spec

            return [toy_cost_spec()]

    registry = load_plugins(entry_points=[], extra=[(TwoControls(), Provider("a", "a", "0", "a")), (Env(), Provider("b", "b", "0", "b"))])
    with pytest.raises(LookupFailed, match="takes 1 controls but model 'toy_integrator' has 2"):
        registry.pairing("toy_integrator", "toy_track")


def test_discovery_is_not_an_import_side_effect() -> None:
    """Importing the core (and the testing package pytest loads everywhere) never walks the entry points."""
    probe = (
        "import importlib.metadata as md; calls = []; "
        "orig = md.entry_points; md.entry_points = lambda **kw: calls.append(kw.get('group')) or orig(**kw); "
        "import lvspc_core, lvspc_core.contracts.registry, lvspc_core.testing, lvspc_core.cli, lvspc_core.config; "
        "from lvspc_core.testing import check_plugin; print(calls.count('lvspc'))"
    )
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "0"


def test_a_lazy_factory_passes_its_arguments_and_validates_its_target() -> None:
    from lvspc_core.contracts.specs import ImageSpec, LazyFactory, SpecError

    wide = LazyFactory("lvspc_core.contracts.specs:ImageSpec", {"height": 4, "width": 6})
    assert wide() == ImageSpec(4, 6) and wide(streams=(3,), stream_names=("rgb",)) == ImageSpec(4, 6, (3,), ("rgb",))
    spec = dataclasses.replace(toy_env_spec(), factory=LazyFactory("lvspc_core.testing.toys:ToyTrackEnv"))
    assert type(spec.factory()).__name__ == "ToyTrackEnv"
    with pytest.raises(SpecError, match="'toys.ToyTrackEnv': a factory given as a string must read"):
        dataclasses.replace(toy_env_spec(), factory=LazyFactory("toys.ToyTrackEnv"))

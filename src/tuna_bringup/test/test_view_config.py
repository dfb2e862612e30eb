"""The view in the run configuration and the launcher's graph."""

import pytest
from tuna_bringup import config, graph, view_core


def _view(cfg):
    return [n for n in graph.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'view']


def test_the_view_is_off_by_default_and_read_only_when_on():
    cfg = config.load_config()
    assert cfg['view'] == {'enabled': False, 'host': '127.0.0.1', 'port': 8765, 'allow': []}
    assert _view(cfg) == []
    cfg = config.load_config(None, {'view': {'enabled': True, 'port': 9001}})
    (view,) = _view(cfg)
    assert (view.package, view.executable) == ('tuna_bringup', 'view')
    assert view.params == {'sim_time': True, 'host': '127.0.0.1', 'port': 9001,
                           'client_publish': False, 'parameters': False}
    cfg = config.load_config(None, {'view': {'enabled': True, 'allow': ['client_publish']}})
    assert _view(cfg)[0].params['client_publish'] is True


def test_the_config_names_the_cores_capabilities():
    assert set(config.VIEW_CAPABILITIES) == set(view_core.CAPABILITIES)


@pytest.mark.parametrize('over,needle', [
    ({'enabled': 'yes'}, 'view.enabled'),
    ({'port': 70000}, 'view.port'),
    ({'port': True}, 'view.port'),
    ({'host': ''}, 'view.host'),
    ({'allow': ['services']}, 'view.allow'),
    ({'colour': 'red'}, 'unknown key view.colour'),
])
def test_refusals(over, needle):
    with pytest.raises(ValueError) as err:
        config.load_config(None, {'view': over})
    assert needle in str(err.value)

"""Frame names of one fish among several."""

from tuna_common import names


def test_frame_prefix_is_empty_in_the_default_namespace_only() -> None:
    assert names.frame_prefix(names.DEFAULT_NAMESPACE) == ''
    assert names.frame_prefix('/fish2') == 'fish2/'
    assert names.frame_prefix('/lab/fish2') == 'lab/fish2/'
    for ns in ('/tuna', '/fish2', '/lab/fish2'):
        assert names.frame_prefix_problem(names.frame_prefix(ns)) == ''


def test_bad_frame_prefixes_are_refused_with_the_rule() -> None:
    for bad in ('/fish2/', 'fish2', 'a b/', 'a//'):
        assert 'must be' in names.frame_prefix_problem(bad), bad

"""Packaging that tells the truth: what each package imports is what its package.xml declares
(rosdep keys for third-party modules, package names for ROS and workspace packages), what is
imported is pinned in the requirements file of its kind (runtime: requirements.txt; tests,
lint and scripts: requirements-test.txt; the optional Ray extra: requirements-ray.txt, its
modules only in OPTIONAL), and pytest.ini collects every test folder there is.

Read from the sources (ast), not by importing them: a module imported inside a function counts.
"""

import ast
import importlib.metadata
import os
import re
import sys
from typing import Dict, Iterable, List, Set, Tuple
import xml.etree.ElementTree as ET

from ament_index_python.packages import get_packages_with_prefixes
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SRC = os.path.join(ROOT, 'src')

# Third-party module -> its rosdep key. Debian-packaged modules by their Debian (and rosdep)
# name; modules only on PyPI by the '<python3-name>-pip' convention of rosdistro's python.yaml.
# A module missing here fails the test: add its key.
ROSDEP_KEY = {
    'numpy': 'python3-numpy',
    'scipy': 'python3-scipy',
    'sympy': 'python3-sympy',
    'numba': 'python3-numba',
    'matplotlib': 'python3-matplotlib',
    'yaml': 'python3-yaml',
    'serial': 'python3-serial',
    'PIL': 'python3-pil',
    'websockets': 'python3-websockets',
    'optuna': 'python3-optuna',
    'sqlalchemy': 'python3-sqlalchemy',
    'pytest': 'python3-pytest',
    'hypothesis': 'python3-hypothesis',
    'mcap': 'python3-mcap-pip',
    'mcap_ros2': 'python3-mcap-ros2-support-pip',
    'rosbags': 'python3-rosbags-pip',
    'foxglove': 'python3-foxglove-sdk-pip',
    'yourdfpy': 'python3-yourdfpy-pip',
    'ray': 'python3-ray-pip',
}

# Optional extras: module -> the requirements file that pins it (installed by `make ray` and
# `make test`, not by `make setup`). Only these modules may come from an extra.
OPTIONAL = {'ray': 'requirements-ray.txt'}

# Test-only imports of a workspace package that depends on the importing one: declaring them
# (test_depend) would make a dependency cycle, which colcon refuses to order. These tests
# exercise the importer through its downstream user; every such import is listed here, so a
# new one is a decision, not an accident.
DOWNSTREAM_TEST_IMPORTS = {
    ('tuna_cpg', 'tuna_sim'),            # the CPG against the simulator's swimming fish
    ('tuna_joint_control', 'tuna_sim'),  # the controllers on the simulated joints
    ('tuna_sim', 'tuna_bringup'),        # the optimiser's study against the launcher's config
}

# Imports that use another package's interfaces at run time: a lifecycle node serves
# lifecycle_msgs' services and publishes its transitions.
IMPLIED = {'rclpy.lifecycle': 'lifecycle_msgs'}

# Declared without an import: what a package needs at run time but never imports.
NOT_IMPORTED = {'rosidl_default_runtime', 'python3-pytest'}


def _read(path: str) -> str:
    with open(path, encoding='utf-8') as f:
        return f.read()


def _imports(files: Iterable[str]) -> Dict[str, Set[str]]:
    """Top-level module -> the files importing it (absolute imports only)."""
    out: Dict[str, Set[str]] = {}
    for f in files:
        tree = ast.parse(_read(f), f)
        for n in ast.walk(tree):
            if isinstance(n, ast.Import):
                names = [a.name for a in n.names]
            elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                names = [n.module]
            else:
                continue
            for name in names:
                for module in (name.split('.')[0], IMPLIED.get(name)):
                    if module:
                        out.setdefault(module, set()).add(os.path.relpath(f, ROOT))
    return out


def _py_files(folder: str) -> List[str]:
    return sorted(os.path.join(d, f) for d, _, fs in os.walk(folder)
                  for f in fs if f.endswith('.py'))


def _local_modules(*folders: str) -> Set[str]:
    """Modules a test or script imports from its own folder or from bench/ and scripts/ (on
    sys.path there: conftest, sibling test modules, bench_motion, calibrate_sim)."""
    names = set()
    for folder in (*folders, os.path.join(ROOT, 'bench'), os.path.join(ROOT, 'scripts')):
        names |= {f[:-3] for f in os.listdir(folder) if f.endswith('.py')}
    return names


class Package:
    """One package of src/: its package.xml and its Python sources."""

    def __init__(self, folder: str) -> None:
        xml = ET.parse(os.path.join(folder, 'package.xml')).getroot()
        self.folder = folder
        self.name = xml.findtext('name')
        self.build_type = xml.find('export/build_type').text
        self.runtime = {e.text for tag in ('depend', 'exec_depend') for e in xml.iter(tag)}
        self.test = {e.text for e in xml.iter('test_depend')}
        module = os.path.join(folder, self.name)
        test = os.path.join(folder, 'test')
        self.run_imports = _imports(_py_files(module)) if os.path.isdir(module) else {}
        self.test_imports = _imports(_py_files(test)) if os.path.isdir(test) else {}
        self.local = _local_modules(test) if os.path.isdir(test) else set()


PACKAGES = [Package(os.path.join(SRC, p)) for p in sorted(os.listdir(SRC))
            if os.path.isfile(os.path.join(SRC, p, 'package.xml'))]
WORKSPACE = {p.name for p in PACKAGES}
PYTHON_PACKAGES = [p for p in PACKAGES if p.build_type == 'ament_python']


def _ros_packages() -> Set[str]:
    return set(get_packages_with_prefixes())


def _key(module: str, ros: Set[str]) -> str:
    """The name package.xml declares ``module`` by ('' for the standard library)."""
    if module in sys.stdlib_module_names:
        return ''
    if module in WORKSPACE or module in ros:
        return module
    assert module in ROSDEP_KEY, f'{module}: no rosdep key known (add it to ROSDEP_KEY)'
    return ROSDEP_KEY[module]


def _problems(pkg: Package, ros: Set[str]) -> List[str]:
    """What pkg's package.xml leaves out, or declares that nothing of pkg uses."""
    out = []
    used = set()
    for kind, imports, declared in (('exec_depend', pkg.run_imports, pkg.runtime),
                                    ('test_depend', pkg.test_imports, pkg.runtime | pkg.test)):
        for module, files in sorted(imports.items()):
            if module == pkg.name or (kind == 'test_depend' and module in pkg.local):
                continue
            key = _key(module, ros)
            used.add(key)
            if not key or key in declared:
                continue
            if kind == 'test_depend' and (pkg.name, module) in DOWNSTREAM_TEST_IMPORTS:
                continue
            out.append(f'{pkg.name}: <{kind}>{key}</{kind}> missing '
                       f'(import {module} in {", ".join(sorted(files))})')
    for key in sorted((pkg.runtime | pkg.test) - used - NOT_IMPORTED):
        out.append(f'{pkg.name}: declares {key}, which none of its modules imports')
    return out


@pytest.mark.parametrize('pkg', PYTHON_PACKAGES, ids=lambda p: p.name)
def test_package_xml_declares_every_import(pkg: Package) -> None:
    assert pkg.run_imports, f'{pkg.name}: no sources found'
    problems = _problems(pkg, _ros_packages())
    assert not problems, '\n'.join(problems)


def test_the_check_fails_on_an_undeclared_import() -> None:
    """The check above can fail: take one declared dependency away from a real package."""
    sim = next(p for p in PACKAGES if p.name == 'tuna_sim')
    ros = _ros_packages()
    assert not _problems(sim, ros)
    for key in ('python3-numba', 'tuna_cpg', 'sensor_msgs'):
        sim.runtime.discard(key)
        assert any(f'<exec_depend>{key}</exec_depend> missing' in p
                   for p in _problems(sim, ros)), key
        sim.runtime.add(key)
    sim.runtime.add('python3-websockets')
    assert _problems(sim, ros) == ['tuna_sim: declares python3-websockets, which none of its '
                                   'modules imports']
    sim.runtime.discard('python3-websockets')


def test_downstream_test_imports_are_still_made() -> None:
    """Each allowed cycle-breaking import is made by a test (a stale entry fails)."""
    for name, module in DOWNSTREAM_TEST_IMPORTS:
        pkg = next(p for p in PACKAGES if p.name == name)
        assert module in pkg.test_imports, (name, module)
        assert name in next(p for p in PACKAGES if p.name == module).runtime, (name, module)


def _pins(path: str) -> Dict[str, str]:
    """Normalised distribution name -> pinned version of one requirements file."""
    out = {}
    for line in _read(path).splitlines():
        line = line.split('#')[0].strip()
        if line:
            m = re.fullmatch(r'([A-Za-z0-9_.\-]+)(\[[a-z,]+\])?==([^\s;]+)', line)
            assert m, f'{os.path.basename(path)}: {line!r} is not an exact pin'
            out[_norm(m.group(1))] = m.group(3)
    return out


def _norm(dist: str) -> str:
    return re.sub(r'[-_.]+', '-', dist).lower()


def _requirement_problems(imports: Dict[str, Set[str]], pinned: Dict[str, str],
                          where: str, ros: Set[str]) -> List[str]:
    """Third-party modules imported but not pinned (by the distribution that provides them)."""
    dists = importlib.metadata.packages_distributions()
    out = []
    for module, files in sorted(imports.items()):
        if module in sys.stdlib_module_names or module in WORKSPACE or module in ros:
            continue
        provided = {_norm(d) for d in dists.get(module, [])}
        if not provided:
            continue  # a local helper module (conftest, bench_motion, ...)
        if not provided & set(pinned):
            out.append(f'{module} ({", ".join(sorted(provided))}) is imported by '
                       f'{", ".join(sorted(files))} but not pinned in {where}')
    return out


def _extras() -> Dict[str, Dict[str, str]]:
    """Requirements file of an extra -> its pins."""
    return {name: _pins(os.path.join(ROOT, name)) for name in sorted(set(OPTIONAL.values()))}


def test_requirements_are_split_by_what_imports_them() -> None:
    run = _pins(os.path.join(ROOT, 'requirements.txt'))
    test = _pins(os.path.join(ROOT, 'requirements-test.txt'))
    assert not set(run) & set(test), 'pinned twice'
    for dist, version in run.items():
        assert importlib.metadata.version(dist) == version, dist
    for dist, version in test.items():
        assert importlib.metadata.version(dist) == version, dist
    extras = _extras()
    for name, pins in extras.items():   # make test installs them
        assert not set(pins) & (set(run) | set(test)), f'{name}: pinned twice'
        for dist, version in pins.items():
            assert importlib.metadata.version(dist) == version, (name, dist)
    # An optional module is pinned by its distribution in its extra, and by nothing else.
    optional = {_norm(d): extras[name][_norm(d)] for module, name in OPTIONAL.items()
                for d in importlib.metadata.packages_distributions()[module]}
    ros = _ros_packages()
    runtime: Dict[str, Set[str]] = {}
    for p in PYTHON_PACKAGES:
        for module, files in p.run_imports.items():
            runtime.setdefault(module, set()).update(files)
    problems = _requirement_problems(runtime, {**run, **optional},
                                     'requirements.txt (or an extra: OPTIONAL)', ros)
    others: Dict[str, Set[str]] = {}
    for p in PYTHON_PACKAGES:
        for module, files in p.test_imports.items():
            others.setdefault(module, set()).update(files)
    for folder in ('tests', 'bench', 'scripts'):
        for module, files in _imports(_py_files(os.path.join(ROOT, folder))).items():
            others.setdefault(module, set()).update(files)
    problems += _requirement_problems(others, {**run, **test, **optional},
                                      'requirements.txt or requirements-test.txt', ros)
    assert not problems, '\n'.join(problems)
    # ... and the check can fail: a runtime import pinned only for the tests, and one that
    # only an extra's dependencies pin (requests comes with ray, it is not OPTIONAL).
    assert _requirement_problems({'hypothesis': {'x.py'}}, run, 'requirements.txt', ros)
    assert _requirement_problems({'requests': {'x.py'}}, {**run, **optional},
                                 'requirements.txt', ros)


def _testpaths() -> List[str]:
    text = _read(os.path.join(ROOT, 'pytest.ini'))
    m = re.search(r'^testpaths\s*=\s*(.+)$', text, re.M)
    return m.group(1).split()


def _test_folders() -> Tuple[str, ...]:
    folders = [os.path.relpath(os.path.join(p.folder, 'test'), ROOT) for p in PACKAGES
               if os.path.isdir(os.path.join(p.folder, 'test'))]
    return (*folders, 'tests')


def test_pytest_collects_every_test_folder_and_only_those() -> None:
    paths = _testpaths()
    for path in paths:
        assert os.path.isdir(os.path.join(ROOT, path)), f'pytest.ini: {path} does not exist'
    assert sorted(paths) == sorted(_test_folders())
    for folder in _test_folders():
        assert any(f.startswith('test_') and f.endswith('.py')
                   for f in os.listdir(os.path.join(ROOT, folder))), f'{folder}: no tests'

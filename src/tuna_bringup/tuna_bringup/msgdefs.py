"""Full ``ros2msg`` definitions (a type's .msg text followed by its dependencies).

This is the schema text rosbag2's MCAP storage writes: the top-level definition, then for each
nested type, depth first and once each, a separator line of 80 '=' and ``MSG: pkg/Type``.
"""

import importlib
import os
import re
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

PRIMITIVES = {
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
}
SEPARATOR = '=' * 80

_FIELD = re.compile(r'^\s*([A-Za-z0-9_/]+)(?:<=\d+)?(\[[^\]]*\])?\s+([A-Za-z0-9_]+)(.*)$')


class DefinitionNotFound(LookupError):
    pass


def _prefixes(search: Optional[Sequence[str]]) -> List[str]:
    if search is not None:
        return list(search)
    return [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]


def _split(type_name: str) -> tuple:
    """'std_msgs/msg/Header' or 'std_msgs/Header' -> ('std_msgs', 'Header')."""
    parts = type_name.split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise ValueError(f'not a message type name: {type_name!r}')


def msg_text(type_name: str, search: Optional[Sequence[str]] = None) -> str:
    """The .msg file text of ``type_name``, looked up in share/<pkg>/msg of each prefix."""
    pkg, name = _split(type_name)
    for prefix in _prefixes(search):
        path = os.path.join(prefix, 'share', pkg, 'msg', name + '.msg')
        if os.path.isfile(path):
            with open(path, encoding='utf-8') as f:
                return f.read()
    raise DefinitionNotFound(f'no definition of {pkg}/msg/{name} under AMENT_PREFIX_PATH')


def _fields(text: str) -> Iterator[Tuple[str, bool]]:
    """(type, is_array) of each field of a .msg text, in order; constants and comments skipped."""
    for raw in text.splitlines():
        line = raw.split('#', 1)[0].strip()
        m = _FIELD.match(line) if line else None
        if m is None:
            continue
        ftype, array, _, rest = m.groups()
        if not rest.lstrip().startswith('='):
            yield ftype, bool(array)


def nested_types(text: str, pkg: str) -> List[str]:
    """Nested message types ('pkg/Type') used by the fields of a .msg text, in order."""
    out: List[str] = []
    for ftype, _ in _fields(text):
        if ftype in PRIMITIVES:
            continue
        if ftype == 'Header':
            ftype = 'std_msgs/Header'
        elif '/' not in ftype:
            ftype = f'{pkg}/{ftype}'
        if ftype not in out:
            out.append(ftype)
    return out


def full_definition(type_name: str, search: Optional[Sequence[str]] = None) -> str:
    """The rosbag2-style concatenated definition of ``type_name`` with all dependencies."""
    pkg, name = _split(type_name)
    top = msg_text(type_name, search)
    seen: Dict[str, str] = {}

    def visit(t_pkg: str, text: str) -> None:
        for dep in nested_types(text, t_pkg):
            if dep in seen:
                continue
            dep_text = msg_text(dep, search)
            seen[dep] = dep_text
            visit(dep.split('/')[0], dep_text)

    visit(pkg, top)
    parts = [top.rstrip('\n')]
    for dep, text in seen.items():
        parts.append(f'{SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}')
    return '\n'.join(parts) + '\n'


def first_field_is_stamp(type_name: str, search: Optional[Sequence[str]] = None) -> bool:
    """True when the serialized message starts with a builtin_interfaces/Time.

    That holds when the first field is a std_msgs/Header or a builtin_interfaces/Time, so the
    message's own time can be read from the first 8 CDR bytes without deserializing.
    """
    for ftype, array in _fields(msg_text(type_name, search)):
        return not array and ftype in ('std_msgs/Header', 'Header', 'builtin_interfaces/Time')
    return False


def message_class(type_name: str):
    """The Python class of 'pkg/msg/Type' (imports the generated module)."""
    pkg, name = _split(type_name)
    return getattr(importlib.import_module(f'{pkg}.msg'), name)

"""The package's structure: the core imports no ROS, each core package imports only what
docs/layout.md allows it, each package says what it owns, and the
layout page (docs/layout.md) matches the tree."""

import ast
import os
import pkgutil
import re

from repo_paths import ROOT
import stewart_vision

PACKAGE = os.path.join(ROOT, 'stewart_vision')
SHELL = ('ros', 'tools')          # the parts that may import rclpy
ROS_MODULES = re.compile(r'^(rclpy|rcl_interfaces|builtin_interfaces|ament_index_python|'
                         r'rosidl\w*|rosgraph_msgs|\w+_msgs|std_srvs|tf2\w*)(\.|$)')


def core_modules():
    for info in pkgutil.walk_packages([PACKAGE], 'stewart_vision.'):
        parts = info.name.split('.')
        if len(parts) > 1 and parts[1] in SHELL:
            continue
        yield info.name


def module_file(name):
    path = os.path.join(ROOT, *name.split('.'))
    return os.path.join(path, '__init__.py') if os.path.isdir(path) else path + '.py'


def imported_names(path):
    tree = ast.parse(open(path, encoding='utf-8').read())
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and not node.level:
            yield node.module or ''


def test_no_core_module_imports_ros_or_ament():
    offenders = {}
    modules = list(core_modules())
    assert len(modules) > 20, modules
    for name in modules:
        bad = sorted({m for m in imported_names(module_file(name)) if ROS_MODULES.match(m)})
        if bad:
            offenders[name] = bad
    assert offenders == {}, f'core modules importing ROS: {offenders}'


def test_the_boundary_check_sees_a_ros_import(tmp_path):
    probe = tmp_path / 'probe.py'
    probe.write_text('def f():\n    from rclpy.node import Node\n    import sensor_msgs.msg\n')
    assert {m for m in imported_names(str(probe)) if ROS_MODULES.match(m)} == {
        'rclpy.node', 'sensor_msgs.msg'}


def test_every_package_says_what_it_owns():
    for info in pkgutil.walk_packages([PACKAGE], 'stewart_vision.'):
        if info.ispkg:
            doc = ast.get_docstring(ast.parse(open(module_file(info.name)).read()))
            assert doc and len(doc) > 40, f'{info.name}/__init__.py needs a docstring'
    assert stewart_vision.__doc__


def layout_block():
    text = open(os.path.join(ROOT, 'docs', 'layout.md'), encoding='utf-8').read()
    m = re.search(r'<!-- layout:begin -->\n```\n(.*?)```\n<!-- layout:end -->', text, re.S)
    assert m, 'docs/layout.md needs a layout tree between <!-- layout:begin/end --> markers'
    return m.group(1)


def test_layout_page_lists_every_module_and_package():
    block = layout_block()
    listed = set(re.findall(r'([\w]+(?:\.py|/))', block))
    want = set()
    for info in pkgutil.walk_packages([PACKAGE], 'stewart_vision.'):
        leaf = info.name.rsplit('.', 1)[1]
        want.add(leaf + '/' if info.ispkg else leaf + '.py')
    missing, stale = want - listed, {x for x in listed - want if x.endswith('.py')} - {
        'setup.py'}
    assert not missing, f'docs/layout.md lacks {sorted(missing)}'
    assert not stale, f'docs/layout.md lists modules that do not exist: {sorted(stale)}'


# --- the import rules of docs/layout.md -------------------------------------------------------
EVERY_PACKAGE = 'every package'


def import_rules() -> dict[str, set[str]]:
    """{part: the parts of the package it may import}, from the table of docs/layout.md; the
    row 'every package' is what every core package may import besides its own row."""
    text = open(os.path.join(ROOT, 'docs', 'layout.md'), encoding='utf-8').read()
    m = re.search(r'<!-- imports:begin -->\n(.*?)<!-- imports:end -->', text, re.S)
    assert m, 'docs/layout.md needs an import table between <!-- imports:begin/end --> markers'
    rules = {}
    for line in m.group(1).splitlines()[2:]:
        parts, allowed = [c.strip() for c in line.strip().strip('|').split('|')]
        names = set(re.findall(r'`(\w+)/?`', allowed))
        assert names or allowed == 'nothing', f'docs/layout.md: cannot read {line!r}'
        for part in re.findall(r'`(\w+)/?`', parts) or [parts]:
            rules[part] = names
    return rules


def package_imports(path: str, module: str):
    """The parts of stewart_vision that the file of ``module`` imports, anywhere in it
    (functions' lazy imports too), with the line: yields (part, line)."""
    tree = ast.parse(open(path, encoding='utf-8').read())
    package = module.split('.')[:-1] if not path.endswith('__init__.py') else module.split('.')
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ''
            if node.level:
                base = '.'.join(package[:len(package) - node.level + 1] + ([base] if base else []))
            targets = [f'{base}.{a.name}' for a in node.names] if base == 'stewart_vision' \
                else [base]
        else:
            continue
        for target in targets:
            parts = target.split('.')
            if parts[0] == 'stewart_vision' and len(parts) > 1:
                yield parts[1], node.lineno


def import_violations(root: str, rules: dict[str, set[str]]) -> list[str]:
    """Every import in the core modules under ``root`` (a stewart_vision folder) that the
    rules do not allow, as 'module:line imports part'."""
    shared = rules.get(EVERY_PACKAGE, set())
    bad = []
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if os.path.exists(os.path.join(folder, d, '__init__.py')))
        rel = os.path.relpath(folder, root).split(os.sep)
        rel = [] if rel == ['.'] else rel
        if rel and rel[0] in SHELL:
            continue
        for file in sorted(f for f in files if f.endswith('.py')):
            leaf = file[:-3]
            parts = ['stewart_vision', *rel] + ([] if leaf == '__init__' else [leaf])
            if len(parts) == 1:
                continue                    # stewart_vision/__init__.py: a docstring
            own, top_level = parts[1], not rel
            name = '.'.join(parts)
            if own not in rules:
                bad.append(f'{name}: {own} has no row in the import table of docs/layout.md')
                continue
            allowed = rules[own] | {own} | (set() if top_level else shared)
            for part, line in package_imports(os.path.join(folder, file), name):
                if part not in allowed:
                    bad.append(f'{name}:{line} imports {part}')
    return bad


def test_every_core_package_imports_only_what_the_layout_page_allows():
    rules = import_rules()
    core = {name.split('.')[1] for name in core_modules()}
    assert core - set(rules) == set(), f'docs/layout.md: no import rule for {core - set(rules)}'
    assert set(rules) - core - {EVERY_PACKAGE} == set(), 'rules for parts that do not exist'
    assert rules['monitoring'] == set() and rules['camera'] == {'geometry'}, rules
    assert import_violations(PACKAGE, rules) == []


def test_the_import_check_sees_a_violation_lazy_or_relative(tmp_path):
    root = tmp_path / 'stewart_vision'
    (root / 'geometry').mkdir(parents=True)
    (root / 'monitoring').mkdir()
    for pkg in (root, root / 'geometry', root / 'monitoring'):
        (pkg / '__init__.py').write_text('"""x"""\n')
    (root / 'yaml_files.py').write_text('import yaml\n')
    (root / 'geometry' / 'pose.py').write_text(
        'from stewart_vision.yaml_files import read_yaml_mapping\n'
        'from . import other\n'
        'def f():\n    from stewart_vision.monitoring.status import OK\n')
    (root / 'monitoring' / 'status.py').write_text(
        'from .. import geometry\nimport stewart_vision.monitoring.stream_rate\n')
    rules = {EVERY_PACKAGE: {'yaml_files'}, 'yaml_files': set(), 'geometry': set(),
             'monitoring': set()}
    assert sorted(import_violations(str(root), rules)) == [
        'stewart_vision.geometry.pose:4 imports monitoring',
        'stewart_vision.monitoring.status:1 imports geometry']

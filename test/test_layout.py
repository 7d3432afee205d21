"""The package's structure: the core imports no ROS, each package says what it owns, and the
layout page (docs/layout.md) matches the tree."""

import ast
import os
import pkgutil
import re

import stewart_vision

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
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

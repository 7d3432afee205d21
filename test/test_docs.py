"""The shipped YAML and the parameter tables of docs/parameters.md follow the nodes' specs; CI
runs the README's test command."""

import os

import yaml

from stewart_vision.ros import node_specs

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def read(*parts):
    with open(os.path.join(ROOT, *parts), encoding='utf-8') as f:
        return f.read()


def test_pipeline_yaml_is_generated_from_the_specs():
    assert read('config', 'pipeline.yaml') == node_specs.pipeline_yaml(), \
        'run: python -m stewart_vision.ros.node_specs --write'


def test_pipeline_yaml_is_a_ros_params_file():
    doc = yaml.safe_load(read('config', 'pipeline.yaml'))
    # Wildcard keys: the same file applies under any namespace (README: a second platform).
    assert set(doc) >= {'/**/sim', '/**/camera_a', '/**/camera_c', '/**/marker_detector',
                        '/**/pose_estimator'}
    assert doc['/**/camera_b']['ros__parameters']['camera_name'] == 'camera_b'
    assert doc['/**/marker_detector']['ros__parameters']['detector']['scale_factor'] == 30


def test_parameter_page_tables_follow_the_specs():
    text = read(node_specs.PARAMETERS_PAGE)
    # Without its markers the page would pass the comparison below untouched.
    assert text.count(node_specs.BEGIN) == 1 and text.count(node_specs.END) == 1
    assert node_specs.with_tables(text) == text, \
        'run: python -m stewart_vision.ros.node_specs --write'
    for node in node_specs.all_specs():
        assert node in text


def test_readme_links_the_parameter_page():
    assert '](docs/parameters.md)' in read('README.md')


def test_ci_runs_the_readme_test_command():
    assert 'dev/test.sh' in read('README.md')
    assert './dev/test.sh' in read('.ci', 'run')

"""The documentation: the shipped YAML and the parameter tables of docs/parameters.md follow
the nodes' specs; docs/performance.md is what the benchmarks' results files give; the README
stays a short user's document whose relative links (and those of docs/) lead to files that
exist; CI runs the README's test command."""

import glob
import os
import re

import yaml

from repo_paths import ROOT
from stewart_vision.ros import node_specs

README_MAX_LINES = 260
# [text](target) and ![alt](target); the target ends at whitespace or ')'.
LINK = re.compile(r'!?\[[^\]]*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')


def read(*parts):
    with open(os.path.join(ROOT, *parts), encoding='utf-8') as f:
        return f.read()


def markdown_pages():
    pages = ['README.md'] + sorted(
        os.path.relpath(p, ROOT)
        for p in glob.glob(os.path.join(ROOT, 'docs', '**', '*.md'), recursive=True))
    assert len(pages) > 1, 'docs/ has no pages'
    return pages


def relative_links(text):
    """(path, anchor) of each relative link; path '' for an anchor within the page."""
    # Code blocks and inline code are not links.
    text = re.sub(r'```.*?```', '', text, flags=re.S)
    text = re.sub(r'`[^`\n]*`', '', text)
    for target in LINK.findall(text):
        if re.match(r'[a-z][a-z0-9+.-]*:', target, re.I):
            continue  # http:, https:, mailto:, ...
        path, _, anchor = target.partition('#')
        yield path, anchor


def anchors(text):
    """GitHub's heading anchors: lower case, punctuation but '-' and '_' dropped, spaces '-'."""
    text = re.sub(r'```.*?```', '', text, flags=re.S)
    return {re.sub(r'[^\w\- ]', '', h.strip().lower()).replace(' ', '-')
            for h in re.findall(r'^#{1,6} (.+)$', text, re.M)}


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


def test_performance_page_is_generated_from_the_results():
    from benchmarks import report
    assert read('docs', 'performance.md') == report.page_from_files(), \
        'run: python -m benchmarks.report'


def test_readme_headline_numbers_are_generated_from_the_results():
    from benchmarks import report
    assert read('README.md') == report.readme_from_files(), 'run: python -m benchmarks.report'


def test_every_results_file_is_on_the_performance_page():
    from benchmarks import report
    with open(report.TEMPLATE, encoding='utf-8') as f:
        named = {m.group(2) for m in map(report.DIRECTIVE.match, f.read().splitlines()) if m}
    results = report.load_all()
    assert results and set(results) == named
    for name, record in results.items():
        assert record['tables'], name
        # A file not written by a run says where its numbers come from.
        assert record.get('source') or record['commit'] and record['machine']['cpu'], name


def test_readme_links_the_parameter_page():
    assert '](docs/parameters.md)' in read('README.md')


def test_readme_is_a_users_document():
    lines = read('README.md').count('\n')
    assert lines <= README_MAX_LINES, \
        f'README.md has {lines} lines (at most {README_MAX_LINES}): move reference to docs/'


def test_relative_links_lead_to_files_that_exist():
    broken = []
    for page in markdown_pages():
        folder = os.path.dirname(os.path.join(ROOT, page))
        for path, anchor in relative_links(read(page)):
            target = os.path.normpath(os.path.join(folder, path)) if path else \
                os.path.join(ROOT, page)
            if not os.path.isfile(target):
                broken.append(f'{page}: {path}')
            elif anchor and target.endswith('.md') and \
                    anchor not in anchors(read(os.path.relpath(target, ROOT))):
                broken.append(f'{page}: {path}#{anchor} (no such heading)')
    assert not broken, broken


def test_link_check_sees_links():
    # The check above must not pass by finding nothing.
    found = list(relative_links('a [p](docs/x.md#y) ![i](docs/p.png) [w](https://x.org) '
                                '[s](#z) `[c](no.md)`'))
    assert found == [('docs/x.md', 'y'), ('docs/p.png', ''), ('', 'z')]
    assert len(list(relative_links(read('README.md')))) >= 5
    assert anchors('# A title\n## `camera_a / camera_b`\n### Why (1) it\'s so\n') == {
        'a-title', 'camera_a--camera_b', 'why-1-its-so'}


def test_ci_runs_the_readme_test_command():
    assert 'dev/test.sh' in read('README.md')
    assert './dev/test.sh' in read('.ci', 'run')

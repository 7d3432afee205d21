"""Commit messages: a subject of at most 72 characters, then a blank line before any body.

Checked on every commit since the rule was adopted (the descendants of RULE_FROM); the
checkout's history is the truth, so a commit that breaks the rule fails here, and
dev/hooks/commit-msg refuses it before it is made."""

import shutil
import subprocess
from pathlib import Path

import pytest
from repo_paths import ROOT as _ROOT

ROOT = Path(_ROOT)
# The last commit of the long-subject history; every later commit follows the rule.
RULE_FROM = '9d010a0'
# Later commits that landed a few characters over before this test existed (history is not
# rewritten once it has landed).
LANDED_OVER = {'2f95c60', '67cca81', '6ee8e66'}
MAX_SUBJECT = 72


def _git(*args):
    return subprocess.run(['git', '-C', str(ROOT), *args], capture_output=True, text=True,
                          check=True).stdout


def _commits():
    if shutil.which('git') is None or not (ROOT / '.git').exists():
        pytest.skip('not a git checkout')
    try:
        _git('cat-file', '-e', f'{RULE_FROM}^{{commit}}')
        span = f'{RULE_FROM}..HEAD'
    except subprocess.CalledProcessError:      # a shallow clone: judge what it has
        span = 'HEAD'
    out = _git('log', '--no-merges', '--format=%h%x00%B%x01', span)
    for entry in out.split('\x01'):
        entry = entry.strip('\n')
        if entry:
            sha, message = entry.split('\x00', 1)
            yield sha, message.split('\n')


def test_every_subject_is_at_most_72_characters_with_a_blank_line_after():
    bad = []
    for sha, lines in _commits():
        if sha[:7] in LANDED_OVER:
            continue
        if len(lines[0]) > MAX_SUBJECT:
            bad.append(f'{sha}: subject of {len(lines[0])} characters: {lines[0]!r}')
        elif len(lines) > 1 and lines[1].strip():
            bad.append(f'{sha}: no blank line after the subject')
    assert not bad, '\n'.join(bad)


def test_the_hook_refuses_what_the_test_refuses(tmp_path):
    hook = ROOT / 'dev' / 'hooks' / 'commit-msg'
    cases = {'x' * 72 + '\n\nwhy\n': 0, 'x' * 73 + '\n': 1, 'subject\nno blank line\n': 1,
             'subject\n\n# a comment git strips\n': 0}
    for text, expect in cases.items():
        msg = tmp_path / 'COMMIT_EDITMSG'
        msg.write_text(text)
        assert subprocess.run([str(hook), str(msg)], capture_output=True).returncode == expect, \
            text

"""The session report: PNG plots of a recorded session and a one-page summary (Markdown and
HTML), with matplotlib's Agg backend.

Plots over the session's time (s since its first message, receive time): the leg extensions
and their error against ground truth (same stamps), the pose error per axis, the detection
rate per camera, the latency, and the rejected frame sets with their reasons (/diagnostics).
Lengths are shown in mm, angles in degrees, times in ms.
"""

from __future__ import annotations

import html
import os
from collections import Counter

import numpy as np

from stewart_vision.geometry.platform import LEG_NAMES
from stewart_vision.geometry.pose import matrix_to_rotation_vector, quaternion_to_matrix
from stewart_vision.viz.session import Session

WIDTH_IN, HEIGHT_IN, DPI = 8.0, 4.5, 100
PLOTS = ('legs', 'pose_error', 'detection', 'latency', 'rejections')


def _figure(rows: int = 1):
    import matplotlib
    matplotlib.use('Agg')
    from matplotlib.figure import Figure
    fig = Figure(figsize=(WIDTH_IN, HEIGHT_IN), dpi=DPI)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _empty(ax, text: str) -> None:
    ax.text(0.5, 0.5, text, ha='center', va='center', transform=ax.transAxes, color='0.4')


def pose_errors(session: Session) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(receive times ns, position error (N, 3) m, rotation error (N, 3) rad) of each estimated
    pose with a ground-truth pose of the same stamp; the rotation error is the rotation vector
    of R_est R_truth^T (about the base frame's x, y, z)."""
    truth = session.truth_poses.by_stamp()
    t, dp, dr = [], [], []
    for stamp, received, v in zip(session.poses.stamps_ns, session.poses.received_ns,
                                  session.poses.values):
        g = truth.get(int(stamp))
        if g is None:
            continue
        t.append(received)
        dp.append(v[:3] - g[:3])
        r = quaternion_to_matrix(v[3:]) @ quaternion_to_matrix(g[3:]).T
        dr.append(matrix_to_rotation_vector(r))
    return np.array(t), np.array(dp).reshape(-1, 3), np.array(dr).reshape(-1, 3)


def leg_errors(session: Session) -> tuple[np.ndarray, np.ndarray]:
    truth = session.truth_legs.by_stamp()
    keep = [i for i, s in enumerate(session.legs.stamps_ns) if int(s) in truth]
    err = np.array([session.legs.values[i] - truth[int(session.legs.stamps_ns[i])]
                    for i in keep]).reshape(-1, 6)
    return session.legs.received_ns[keep], err


def detection_rates(session: Session, bin_s: float = 1.0) -> dict:
    """Per camera: (bin centres s since start, fraction of marker messages with a marker,
    marker messages per second)."""
    t0 = session.start_ns
    out = {}
    for cam, s in session.markers.items():
        if not len(s):
            continue
        t = (s.received_ns - t0) * 1e-9
        edges = np.arange(0.0, t.max() + bin_s, bin_s)
        if len(edges) < 2:
            edges = np.array([0.0, bin_s])
        idx = np.clip(np.digitize(t, edges) - 1, 0, len(edges) - 2)
        n = np.bincount(idx, minlength=len(edges) - 1)
        found = np.bincount(idx, weights=s.values[:, 0], minlength=len(edges) - 1)
        ok = n > 0
        out[cam] = ((edges[:-1] + bin_s / 2)[ok], found[ok] / n[ok], n[ok] / bin_s)
    return out


def rejections(session: Session) -> tuple[list, Counter]:
    """(pose-estimator 'rejected' counter over time [(s, count)], reasons: Counter of the
    non-OK messages of the pose estimator and the IK on /diagnostics, one per report)."""
    t0 = session.start_ns
    series, reasons = [], Counter()
    for d in session.diagnostics:
        node = d.name.split(':')[0].strip()
        if node not in ('pose_estimator', 'inverse_kinematics'):
            continue
        rejected = next((v for k, v in d.values.items() if 'rejected' in k), None)
        if node == 'pose_estimator' and rejected is not None:
            try:
                series.append(((d.received_ns - t0) * 1e-9, int(float(rejected))))
            except ValueError:
                pass
        if d.level != 0 and d.message:
            reasons[f'{node}: {d.message}'] += 1
    return series, reasons


def write_report(session: Session, output: str) -> dict:
    """Write the PNGs and ``report.md`` / ``report.html`` into ``output``; returns
    {'plots': {name: path}, 'markdown': path, 'html': path, 'summary': rows}."""
    os.makedirs(output, exist_ok=True)
    t0 = session.start_ns
    plots, summary = {}, []

    def save(fig, name):
        path = os.path.join(output, f'{name}.png')
        fig.savefig(path, format='png', metadata={'Software': None})
        plots[name] = path

    # Legs and their error.
    fig, (ax, ax_err) = _figure(2)
    ax.set_title('Leg extensions (mm)')
    legs = session.legs
    if len(legs):
        t = (legs.received_ns - t0) * 1e-9
        for i, name in enumerate(LEG_NAMES):
            ax.plot(t, legs.values[:, i] * 1e3, lw=1.2, label=name)
        ax.legend(ncol=6, fontsize=7, loc='upper center')
    else:
        _empty(ax, 'no leg_lengths in the bag')
    te, err = leg_errors(session)
    ax_err.set_title('Error against ground truth (mm)')
    if len(te):
        for i in range(6):
            ax_err.plot((te - t0) * 1e-9, err[:, i] * 1e3, lw=1.0)
        rms = float(np.sqrt(np.mean(err ** 2)) * 1e3)
        summary.append(('leg error vs truth, RMS / max', f'{rms:.4f} / '
                        f'{np.abs(err).max() * 1e3:.4f} mm ({len(te)} sets)'))
    else:
        _empty(ax_err, 'no ground truth at the same stamps')
    ax_err.set_xlabel('time (s)')
    summary.insert(0, ('leg-length messages', str(len(legs))))
    save(fig, 'legs')

    # Pose error per axis.
    fig, (ax_p, ax_r) = _figure(2)
    tp, dp, dr = pose_errors(session)
    ax_p.set_title('Pose error against ground truth: position (mm)')
    ax_r.set_title('rotation (deg, about base x, y, z)')
    if len(tp):
        for k, axis in enumerate('xyz'):
            ax_p.plot((tp - t0) * 1e-9, dp[:, k] * 1e3, lw=1.0, label=axis)
            ax_r.plot((tp - t0) * 1e-9, np.degrees(dr[:, k]), lw=1.0, label=axis)
        ax_p.legend(ncol=3, fontsize=7)
        ax_r.legend(ncol=3, fontsize=7)
        summary.append(('pose error RMS x, y, z', ', '.join(
            f'{v:.4f}' for v in np.sqrt(np.mean(dp ** 2, axis=0)) * 1e3) + ' mm'))
        summary.append(('pose error RMS roll, pitch, yaw (base axes)', ', '.join(
            f'{v:.4f}' for v in np.degrees(np.sqrt(np.mean(dr ** 2, axis=0)))) + ' deg'))
    else:
        _empty(ax_p, 'no pose with a ground-truth pose of the same stamp')
    ax_r.set_xlabel('time (s)')
    save(fig, 'pose_error')

    # Detection rate per camera.
    fig, (ax,) = _figure(1)
    ax.set_title('Detection rate per camera (fraction of marker messages with a marker, 1 s bins)')
    rates = detection_rates(session)
    for cam, (t, frac, rate) in rates.items():
        ax.plot(t, frac, marker='o', ms=3, lw=1.2, label=f'{cam} ({rate.mean():.1f} msg/s)')
        s = session.markers[cam]
        summary.append((f'{cam} markers found', f'{int(s.values.sum())} / {len(s)}'))
    if rates:
        ax.legend(fontsize=8)
        ax.set_ylim(-0.05, 1.05)
    else:
        _empty(ax, 'no marker messages in the bag')
    ax.set_xlabel('time (s)')
    save(fig, 'detection')

    # Latency.
    fig, (ax,) = _figure(1)
    tl, lat, meaning = session.latency()
    ax.set_title('Latency (ms): ' + meaning, fontsize=9)
    if len(tl):
        ax.plot((tl - t0) * 1e-9, lat * 1e3, '.-', lw=0.8, ms=3)
        summary.append(('latency median / p99', f'{np.median(lat) * 1e3:.2f} / '
                        f'{np.percentile(lat, 99) * 1e3:.2f} ms ({meaning})'))
    else:
        _empty(ax, meaning)
    ax.set_xlabel('time (s)')
    save(fig, 'latency')

    # Rejected sets and reasons.
    fig, (ax,) = _figure(1)
    series, reasons = rejections(session)
    ax.set_title('Frame sets rejected by the pose estimator (count, /diagnostics)')
    if series:
        t, n = zip(*series)
        ax.step(t, n, where='post', lw=1.5, color='#d62728')
        summary.append(('frame sets rejected (pose estimator)', str(max(n))))
    else:
        _empty(ax, 'no pose_estimator diagnostics in the bag')
    for i, (reason, count) in enumerate(reasons.most_common(4)):
        ax.text(0.01, 0.92 - 0.09 * i, f'{count} x {reason[:90]}', transform=ax.transAxes,
                fontsize=7, color='0.25', va='top')
    ax.set_xlabel('time (s)')
    save(fig, 'rejections')

    duration = 0.0
    if len(legs):
        duration = (legs.received_ns[-1] - t0) * 1e-9
    summary.insert(0, ('session', f'{session.path} ({duration:.1f} s of leg lengths, '
                                  f'{len(session.topics)} topics)'))
    md = ['# Session report', '', '| | |', '|---|---|']
    md += [f'| {k} | {v} |' for k, v in summary]
    md += ['', '## Rejections and warnings (reports on /diagnostics)', '']
    md += [f'- {n} x {r}' for r, n in reasons.most_common()] or ['- none']
    md += ['']
    md += [f'![{name}]({name}.png)' for name in PLOTS]
    md_path = os.path.join(output, 'report.md')
    with open(md_path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(md) + '\n')
    rows = ''.join(f'<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>'
                   for k, v in summary)
    items = ''.join(f'<li>{n} x {html.escape(r)}</li>' for r, n in reasons.most_common()) \
        or '<li>none</li>'
    imgs = ''.join(f'<img src="{name}.png" alt="{name}">' for name in PLOTS)
    html_path = os.path.join(output, 'report.html')
    with open(html_path, 'w', encoding='utf-8') as f:
        f.write('<!doctype html><html><head><meta charset="utf-8"><title>Session report'
                '</title><style>body{font-family:sans-serif;max-width:1650px}img{width:800px;'
                'margin:4px}td{padding:2px 10px}</style></head><body><h1>Session report</h1>'
                f'<table>{rows}</table><h2>Rejections and warnings</h2><ul>{items}</ul>'
                f'{imgs}</body></html>\n')
    return {'plots': plots, 'markdown': md_path, 'html': html_path, 'summary': summary}

"""The report of a bag import: what was read, the clock offsets, the postures kept and every window dropped."""

from __future__ import annotations

import numpy as np

from calib.measurements.rosbag.importer import BagImport, posture_comment


def summary_lines(result: BagImport) -> list[str]:
    """The short report: streams, clock offsets, postures kept, spreads, windows dropped with their reasons."""
    p = result.pairing
    lines = [f"bag {result.bag}"]
    for s in result.streams:
        name = s.request.name
        found = f", {p.windows[name]} still windows" if name in p.windows else ""
        skipped = "".join(f", {n} messages skipped ({why})" for why, n in s.skipped.items())
        frame = f", frame '{s.frame}'" if s.frame else ""
        lines.append(f"  {name} ({s.msgtype}): {len(s.t)} samples{frame}{found}{skipped}")
    for name, o in p.offsets.items():
        how = "given" if o.given else (f"estimated from {o.agreeing} paired windows, limit +-{o.limit:.2f} s"
                                       if np.isfinite(o.limit) else f"estimated from {o.agreeing} paired window")
        lines.append(f"clock offset: {name} = {p.joints_topic} {o.seconds:+.4f} s ({how})")
    lines.append(f"postures kept: {len(p.postures)}")
    q_spread = np.array([np.max(x.q_spread) for x in p.postures])
    lines.append(f"  joint spread (largest joint std per posture): median {np.median(q_spread):.2e} rad, "
                 f"max {q_spread.max():.2e} rad")
    for name in p.postures[0].spreads:
        s = np.array([x.spreads[name] for x in p.postures])
        lines.append(f"  {name} spread (RMS distance to the mean): median {np.median(s) * 1e3:.4f} mm, "
                     f"max {s.max() * 1e3:.4f} mm")
    lines.append(f"windows dropped: {len(p.dropped)}")
    lines += [f"  {d.stream} {d.window.start:.2f}-{d.window.end:.2f} s: {d.reason}" for d in p.dropped]
    return lines


def report_text(result: BagImport) -> str:
    """The full report: the summary, then one line per posture."""
    lines = ["# calib import rosbag", "", *summary_lines(result), "", "postures:"]
    lines += [f"  {k:3d}  {posture_comment(x)}" for k, x in enumerate(result.pairing.postures, start=1)]
    return "\n".join(lines) + "\n"

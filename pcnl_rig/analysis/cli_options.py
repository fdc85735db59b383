"""Command-line options of ``compare`` and ``fit`` (no heavy imports: ``pcnl-rig --help`` builds every parser).

The defaults repeat :class:`~pcnl_rig.analysis.phases.SegmentOptions`' (a test checks they agree).
"""

from __future__ import annotations

import argparse

#: Files whose names end like this are read as CSV; anything else as an MCAP recording.
CSV_HELP = ("RUN is an .mcap recording or a CSV of time, displacement and force (.csv, .csv.gz); "
            "choose CSV columns with --csv-columns and their units with --units.")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """Which trials to use, the CSV mapping and the segmentation options."""
    w = p.add_argument_group("trials")
    w.add_argument("--include-failed", action="store_true",
                   help="also use rig trials that did not end with status success (fail: a safety trip or a fault; "
                        "abort; no_contact; crashed). By default they are left out and listed with their status and "
                        "reason. Imported CSV files have no status and are always used")
    g = p.add_argument_group("CSV import")
    g.add_argument("--csv-columns", metavar="TIME,DISP,FORCE",
                   help="CSV column names of time, displacement and force (default: time_s,displacement_mm,force_N)")
    g.add_argument("--units", metavar="T,D,F",
                   help="units of those columns (time s|ms|us|ns|min; displacement mm|m|cm|um|in; force "
                        "N|mN|kN|lbf|gf; default: s,mm,N)")
    g.add_argument("--force-sign", type=float, default=1.0, choices=(1.0, -1.0),
                   help="-1 if the CSV's force is negative while inserting")
    s = p.add_argument_group("segmentation")
    s.add_argument("--contact-threshold", type=float, default=None, metavar="N",
                   help="force rise (on the smoothed force) that counts as contact, used as given (default: the noise "
                        "band, 5 σ of the smoothed force before motion, at least 0.05 N)")
    s.add_argument("--puncture-drop", type=float, default=None, metavar="N",
                   help="force drop that counts as a puncture, used as given, on rig recordings too (default: the "
                        "noise band, at least 0.1 N; a rig recording: the run summary's punctures)")
    s.add_argument("--puncture-window", type=float, default=2.0, metavar="MM",
                   help="the drop must happen within this much travel (default %(default)s mm)")
    s.add_argument("--knee", type=float, default=0.25, metavar="RATIO",
                   help="also take a knee as the first puncture: the loading slope falling below RATIO times itself "
                        "(default %(default)s; for tissue that gives way without a force drop, like the liver data)")
    s.add_argument("--no-knee", dest="knee", action="store_const", const=None,
                   help="take only force drops as punctures")
    s.add_argument("--knee-window", type=float, default=0.5, metavar="MM",
                   help="travel over which the slopes around a knee are measured (default %(default)s mm)")

"""Reads a run folder's TensorBoard event files with tensorboard's own readers and checks every
scalar against the run's CSV logs (shell/tests/cli_monitor.rs runs it in the pinned venv that
`scripts/venv.sh tensorboard fixtures/requirements-tensorboard.txt` makes).

    python tensorboard_check.py RUN_DIR

Every non-empty cell of progress.csv, eval.csv and model.csv but `step` must be in the event
files exactly once, tagged with its column (with " (file)" added to a column two files share),
at the row's step, with the cell's value rounded to float32; and the event files must hold
nothing else. Prints one summary line; exits 1 with the first difference otherwise.
"""

import csv
import os
import sys

import numpy as np
from tensorboard.backend.event_processing import event_accumulator, event_file_loader

LOGGED = ("progress.csv", "eval.csv", "model.csv")


def fail(msg):
    print("tensorboard_check: " + msg, file=sys.stderr)
    sys.exit(1)


def main(run):
    files = [f for f in LOGGED if os.path.exists(os.path.join(run, f))]
    headers = {}
    rows = {}
    for f in files:
        with open(os.path.join(run, f), newline="") as fh:
            reader = csv.reader(fh)
            headers[f] = next(reader)
            rows[f] = list(reader)

    def tag(f, column):
        shared = any(column in headers[g] for g in files if g != f)
        return "%s (%s)" % (column, f[: -len(".csv")]) if shared else column

    expected = {}
    events_expected = 0
    for f in files:
        step_at = headers[f].index("step")
        for row in rows[f]:
            step = int(row[step_at])
            events_expected += 1
            for column, cell in zip(headers[f], row):
                if column == "step" or cell == "":
                    continue
                key = (tag(f, column), step)
                if key in expected:
                    fail("%s: %s at step %d appears twice in the CSVs" % (f, key[0], step))
                expected[key] = np.float32(float(cell))

    tb = os.path.join(run, "tb")
    paths = [os.path.join(tb, p) for p in sorted(os.listdir(tb)) if "tfevents" in p]
    if not paths:
        fail("no event file in %s" % tb)

    # The raw records, through the loader TensorBoard uses for each file.
    summaries = 0
    versions = []
    for p in paths:
        for event in event_file_loader.EventFileLoader(p).Load():
            if event.HasField("file_version"):
                versions.append(event.file_version)
            elif event.HasField("summary"):
                summaries += 1
    if versions != ["brain.Event:2"] * len(paths):
        fail("file versions %r" % versions)
    if summaries != events_expected:
        fail("%d summary events, the CSVs have %d rows" % (summaries, events_expected))

    # The scalars, through the accumulator TensorBoard's scalar dashboard reads (keeping all).
    acc = event_accumulator.EventAccumulator(tb, size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    got = {}
    for t in acc.Tags()["scalars"]:
        for e in acc.Scalars(t):
            key = (t, e.step)
            if key in got:
                fail("%s at step %d appears twice in the event files" % key)
            got[key] = np.float32(e.value)

    missing = sorted(set(expected) - set(got))
    extra = sorted(set(got) - set(expected))
    if missing:
        fail("%d scalars of the CSVs are not in the event files, e.g. %r" % (len(missing), missing[:3]))
    if extra:
        fail("%d scalars of the event files are not in the CSVs, e.g. %r" % (len(extra), extra[:3]))
    for key, want in expected.items():
        have = got[key]
        if not (have == want or (np.isnan(have) and np.isnan(want))):
            fail("%s at step %d: event file %r, CSV %r" % (key[0], key[1], have, want))
    tags = len({t for t, _ in expected})
    print(
        "tensorboard_check: %d scalars of %d tags in %d events match %s"
        % (len(expected), tags, summaries, ", ".join(files))
    )


if __name__ == "__main__":
    main(sys.argv[1])

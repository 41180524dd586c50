"""Feeding a recorder a synthetic case the way the sim does: events and rows in time order."""


def feed(rec, rows, events) -> None:
    """record() every row, with each (t, text, level) event logged before the first row at or after t."""
    pending = list(events)
    for row in rows:
        while pending and pending[0][0] <= row["t"]:
            rec.event(*pending.pop(0))
        rec.record(row)

"""The GUI tells a refused decision by the status's reason code, never by its prose."""

from hrcc.wire import DecisionRefusal
from hrcc_server.gui.feed import _refusal

STATUS = {"state": "accept_suggestion", "message": "adjustment refused: 0.42 m is beyond the "
          "limit", "target": "block-1", "installed": 0, "total": 4, "stamp": ""}


def test_a_refusal_is_its_code_and_prose_alone_is_none():
    assert _refusal({**STATUS, "refusal": "adjustment_limits"}) is \
        DecisionRefusal.ADJUSTMENT_LIMITS
    assert _refusal(STATUS) is None  # the words "refused" no longer decide it
    assert _refusal({**STATUS, "message": "executing", "refusal": "not_open"}) is \
        DecisionRefusal.NOT_OPEN


def test_a_status_the_gui_cannot_read_is_no_refusal():
    assert _refusal({**STATUS, "refusal": "because", "state": "dancing"}) is None
    assert _refusal({"state": 7}) is None

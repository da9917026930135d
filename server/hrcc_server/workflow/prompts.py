"""Prompts the robot asks and the decisions its human co-worker answers with (Figure 6).

A prompt is published latched on ``/hrcc/prompt``; a decision comes back on ``/hrcc/decision``
(``hrcc.wire.decision_msg``). Each kind has a fixed set of choices (``hrcc.wire.CHOICES``, shared
with every client); the first one is what the ``auto`` policy answers (as the paper's
experiments accepted every suggestion). The types live in ``hrcc.wire_messages``, shared with
the clients; the server's modules import them from here.
"""

from hrcc.wire import Choice, PromptKind
from hrcc.wire_messages import Decision, DecisionError, Prompt, default_decision, parse_decision

__all__ = ["Choice", "Decision", "DecisionError", "Prompt", "PromptKind", "default_decision",
           "parse_decision"]

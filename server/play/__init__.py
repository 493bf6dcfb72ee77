"""The participant's side of the server, once enrolled: one request read top to bottom.

    routes.py   the Request in, the body validated, a Response out
      └─ unit.py    the unit of work: begun, the participant locked, committed (refusals too)
           ├─ store.py    the rows (a dataclass per table) and the compiled statements
           ├─ machine.py  the state machine: the pages' stages and the turns; never commits
           └─ views.py    what the participant may see, built from the rows

docs/architecture.md draws the path; the experimenter's pages use the ORM (``server.models``).
"""

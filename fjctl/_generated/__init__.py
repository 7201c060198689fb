"""Generated numeric modules of the built-in arms (``DO NOT EDIT``; see ``derivations/``)."""

"""Regenerate fjctl/_generated/paper_two_link_payload.py (Section 7 arm with a tip payload m_p).

Run:  python derivations/paper_two_link_payload.py   (same as: fjctl derive paper_two_link_payload)
"""

from fjctl.derive import regenerate_builtin

if __name__ == "__main__":
    print(regenerate_builtin("paper_two_link_payload"))

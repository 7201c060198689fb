"""Regenerate fjctl/_generated/paper_two_link.py (Section 7 arm, M, C, G as printed).

Run:  python derivations/paper_two_link.py   (same as: fjctl derive paper_two_link)
"""

from fjctl.derive import regenerate_builtin

if __name__ == "__main__":
    print(regenerate_builtin("paper_two_link"))

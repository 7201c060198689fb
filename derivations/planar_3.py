"""Regenerate fjctl/_generated/planar_3.py (planar 3-link arm, used by three_link_arm).

Run:  python derivations/planar_3.py   (same as: fjctl derive planar_3)
"""

from fjctl.derive import regenerate_builtin

if __name__ == "__main__":
    print(regenerate_builtin("planar_3"))

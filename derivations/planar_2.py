"""Regenerate fjctl/_generated/planar_2.py: a planar 2-link arm from symbolic link parameters.

Run:  python derivations/planar_2.py   (same as: fjctl derive planar_2)
"""

from fjctl.derive import regenerate_builtin

if __name__ == "__main__":
    print(regenerate_builtin("planar_2"))

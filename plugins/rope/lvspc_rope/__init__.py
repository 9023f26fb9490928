"""lvspc-rope: two KUKA iiwa arms moving a rope into a narrow gap (PyBullet)."""

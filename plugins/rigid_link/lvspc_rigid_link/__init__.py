"""lvspc-rigid-link: the rope treated as a rigid link between two grippers."""

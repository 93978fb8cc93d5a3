"""Joint 3D list-mode MLEM mapper (docs/beyond.md); a package, so that non-editable installs
(pip install ., colcon build) ship it."""

# proto: filled in by its module.

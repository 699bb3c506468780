# client: filled in by its module.

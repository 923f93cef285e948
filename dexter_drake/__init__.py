"""dexter-drake."""

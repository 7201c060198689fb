"""Source templates appended verbatim to every generated arm module."""

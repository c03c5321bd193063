"""replay: a recorded BOP sequence published as a live camera (``fsnet replay``)."""

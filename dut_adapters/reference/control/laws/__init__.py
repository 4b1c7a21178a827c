"""The reference firmware's control laws: every module here registers its laws (:mod:`..registry`)."""

"""``python -m clsafe.book``: the book's command line (:mod:`clsafe.book.cli`)."""

import sys

from clsafe.book.cli import main

sys.exit(main())

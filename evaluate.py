"""Thin entry point: see glamr.evaluate."""
from glamr.evaluate import main

if __name__ == "__main__":
    main()

"""Thin entry point: see glamr.optimize."""
from glamr.optimize import main

if __name__ == "__main__":
    main()

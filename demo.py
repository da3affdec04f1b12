"""Thin entry point: see glamr.demo."""
from glamr.demo import main

if __name__ == "__main__":
    main()

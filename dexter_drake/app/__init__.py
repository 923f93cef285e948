"""The application: command line, runs, reports and analyses. Imports every layer; nothing imports it."""

"""Configuration: scenario files, their schema and rules, the letter's scenario."""

"""Configuration: scenario files, their schema and rules, the letter's scenario.

``scenario`` (the whole scenario and its entry points: ``load_scenario``, ``parse_scenario``,
``letter_scenario``), ``settings`` (each setting declared once), ``fields`` (strict, bounded
types), ``schema`` (one model per table), ``rules`` (cross-field and "no effect" rules),
``messages`` (pydantic's errors as one ``ValidationError``), ``build`` (the library objects),
``letter`` (the letter's defaults), ``files`` (reading input files).
"""

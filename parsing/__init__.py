"""Action parsing (SportsCap Sec. 4.2): a motion -> its semantic attributes and action label (the FINA dive number).

    from parsing.schema import load_schema          # the attribute grammar, data files in parsing/schemas/
    from parsing.api import train, run              # what `sportscap parse train|run` call

Modules: schema (attributes and label grammar), features (motion files -> 90-frame canonical joints and body
rotations; alpha from a prior), data (parsing data sets), model (J/B/P streams, SAMB, black-box head),
training (train, evaluate, save/load, parse one motion), api.
"""

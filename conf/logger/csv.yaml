defaults:
  - logger_schema
kind: csv

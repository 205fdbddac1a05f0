defaults:
  - logger_schema
kind: none

# The models the paper's code used: gemini-1.5-pro-002 (analysis) and gemini-1.5-flash-002
# (rating). Google shut both down on 24 Sep 2025: calling them now answers 404 (a bad_request
# failure). Kept to document the setting; use gemini.yaml for current models.
extends: gemini.yaml
teacher:
  analysis_model: gemini-1.5-pro-002
  rating_model: gemini-1.5-flash-002
  max_output_tokens: 1024

# Gemini over REST (generateContent), the paper's two-stage protocol with current models.
# Key: export GEMINI_API_KEY=...  (several keys from different projects: comma-separated)
extends: prompts_paper.yaml
teacher:
  kind: gemini
  base_url: https://generativelanguage.googleapis.com   # or a proxy / gateway
  analysis_model: gemini-2.5-pro      # stage 1, with the image
  rating_model: gemini-2.5-flash      # stage 2, constrained to the labels (text/x.enum)
  thinking_budget: -1                 # 0 turns thinking off on 2.5 Flash (not on Pro): set it per stage model
  temperature: 0
  max_output_tokens: 2048             # 2.5 models think inside this cap
  concurrency: 4
  requests_per_minute: 60             # quotas are per project, not per key
  max_retries: 4
  timeout_s: 120
  cache_dir: .erlvlm/answers          # the answer store: a repeated query costs nothing
num_ratings: 3
rating_labels: [Bad, Average, Good]

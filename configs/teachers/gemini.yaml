# Gemini over REST (generateContent), the paper's two-stage protocol with current models.
# Key: export GEMINI_API_KEY=...  (several keys from different projects: comma-separated)
extends: prompts_paper.yaml
teacher:
  kind: gemini
  base_url: https://generativelanguage.googleapis.com   # or a proxy / gateway
  analysis_model: gemini-2.5-pro      # stage 1, with the image
  rating_model: gemini-2.5-flash      # stage 2, constrained to the labels (text/x.enum)
  analysis_thinking_budget: -1        # not sent: 2.5 Pro thinks dynamically (it cannot turn it off)
  rating_thinking_budget: 0           # 2.5 Flash: no thinking for a one-word answer
  temperature: 0
  max_output_tokens: 2048             # 2.5 models think inside this cap
  concurrency: 4
  requests_per_minute: 60             # quotas are per project, not per key
  max_retries: 4
  timeout_s: 120
num_ratings: 3
rating_labels: [Bad, Average, Good]

# A local open VLM behind an OpenAI-compatible server, e.g.
#   vllm serve Qwen/Qwen2.5-VL-7B-Instruct --port 8000 --limit-mm-per-prompt '{"image":2}'
# llama.cpp: base_url http://localhost:8080/v1 ; Ollama: http://localhost:11434/v1 ;
# LM Studio: http://localhost:1234/v1 (model = the name the server lists at GET /v1/models).
# The key is optional (OPENAI_API_KEY, or the variable named in teacher.api_key_env).
extends: prompts_paper.yaml
teacher:
  kind: openai
  base_url: http://localhost:8000/v1
  model: Qwen/Qwen2.5-VL-7B-Instruct
  constrained_output: auto            # json_schema; dropped for the run if the server refuses it
  temperature: 0
  max_output_tokens: 1024
  concurrency: 8                      # local servers queue requests; long timeouts
  timeout_s: 300

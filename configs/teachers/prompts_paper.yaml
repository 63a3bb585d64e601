# The paper's prompt templates (ERL-VLM appendix C), as configuration. Placeholders:
# {task} {labels} {label_definitions} {analysis} {n_frames} {n_transitions} {actions}
# (pairwise: {n_frames_1} {actions_1} {n_frames_2} {actions_2}). Literal braces: {{ }}.
# These equal the built-in defaults (a test checks it); copy and edit them for a new task.
teacher:
  prompt:
    analysis: |-
      You will be presented an image of a robot arm performing the task {task}. Please focus on the target object in the task and carefully analyze the image in term of completing the task.
    rating: |-
      {analysis}

      From the above analyses, based on this rating category: [{labels}], how would you rate this image in terms of completing task {task}?
    segment_analysis: |-
      You will be presented with an image containing a segment of the trajectory of a robot performing the task {task}. The trajectory segment contains {n_frames} time steps of visual observations, corresponding to {n_transitions} intermediate actions. Each time step is labelled T0, T1, ... in its top-left corner.

      The intermediate actions are: {actions}.

      Note that when an object is picked up, it appears close to the bottom of the view.

      Please analyze the visual differences between consecutive time steps, reply the changes between consecutive time steps in each line explicitly. For example:
      - Timestep 0 to 1 (Executed action): Your analysis
      - Timestep 1 to 2 (Executed action): Your analysis
      - and so on
      The task is to {task}, analyze this segment in terms of completing the task.
    segment_rating: |-
      {analysis}

      You are tasked with rating the RL agent's performance in completing a task {task}. From the above analyses for {n_transitions} transitions, based on this rating category: [{labels}], where:
      {label_definitions}

      How would you rate each transition in terms of completing task?
      Please reply a single line of list of ratings for {n_transitions} transitions.
      (For example: [rating of transition 1, rating of transition 2, ..., rating of transition {n_transitions}]).
    pair_image_1: |-
      Consider the following two images:
      Image 1:
    pair_image_2: |-
      Image 2:
    pair_analysis: |-
      1. What is shown in Image 1?
      2. What is shown in Image 2?
      3. The goal is to {task}. Is there any difference between Image 1 and Image 2 in terms of achieving the goal?
    pair_rating: |-
      Based on the text below to the questions:
      1. What is shown in Image 1?
      2. What is shown in Image 2?
      3. The goal is to {task}. Is there any difference between Image 1 and Image 2 in terms of achieving the goal?

      {analysis}

      Is the goal better achieved in Image 1 or Image 2? Reply a single line of 0 if the goal is better achieved in Image 1, or 1 if it is better achieved in Image 2. Reply -1 if the text is unsure or there is no difference.
  label_definitions:
    - "The task is not completed."
    - "The task is partially completed, or you believe the transition is critical for achieving the goal, such as the target object appear in the agent's view, but falls short of completion."
    - "The task is completed."

control:
  pitch_hold:
    enabled: true

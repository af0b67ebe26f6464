<?xml version="1.0" encoding="UTF-8"?>
<task name="hold20_far" frames="1">
  <description>Standing upright holding 20 kg with the arms stretched out (after Wilke et al. 1999: 60 cm from the chest): hands 0.60 m in front of and 0.35 m above the L5S1 disc centre, a round example value (C). The in vivo task models/tasks/in_vivo/hold20_far.xml places them by the posture rule of docs/validation.md.</description>
  <subject mass="70" height="1.68"/>
  <posture flexion="0" pelvis-tilt="0" lateral-bending="0" axial-rotation="0"/>
  <hand-load mass="20" x="0.60" y="0.35" z="0"/>
</task>

<?xml version="1.0" encoding="UTF-8"?>
<task name="lift20_round_back" frames="1">
  <description>Lifting a 20 kg crate from the floor bent over with a round back, knees straight (after Wilke et al. 1999): spine flexed 60 deg, pelvis tilted 40 deg, hands 0.45 m in front of and 0.55 m below the L5S1 disc centre, round example values (C). The in vivo task models/tasks/in_vivo/lift20_round_back.xml solves the posture from the crate height (docs/validation.md).</description>
  <subject mass="70" height="1.68"/>
  <posture flexion="60" pelvis-tilt="40" lateral-bending="0" axial-rotation="0"/>
  <hand-load mass="20" x="0.45" y="-0.55" z="0"/>
</task>

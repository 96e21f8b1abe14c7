<?xml version="1.0" encoding="UTF-8"?>
<!-- The seed montage's shape on built-in procedural clips (no data files needed): stages play one
     after another with 300-500 ms crossfades (the run cycle is too short for 500 ms on both sides), and the first stage's overlap blends the loop back. -->
<actor name="montage">
  <activities>
    <activity id="montage">
      <sequence loop="true">
        <stage overlap="500"><clip name="procedural:idle"/></stage>
        <stage overlap="500"><clip name="procedural:walk"/></stage>
        <stage overlap="300"><clip name="procedural:run"/></stage>
        <stage overlap="300"><clip name="procedural:turn_left"/></stage>
        <stage overlap="500"><clip name="procedural:walk"/></stage>
      </sequence>
    </activity>
  </activities>
</actor>

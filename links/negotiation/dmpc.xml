<?xml version="1.0"?>
<!--
  Project MAVLink 2 dialect for DMPC negotiation messages.

  common.xml (and what it includes) comes from pymavlink's shipped
  dialects/v20 directory; links/dialect.py copies those files next to this one
  at generation time. The id below is in a range no pymavlink-shipped dialect
  uses (icarous takes 42000-42001, others 50000+).

  Field order on the wire: MAVLink 2 sorts fields by type size (largest
  first), so `data` (uint8_t array) is the last field of the payload and
  MAVLink 2 trailing-zero truncation only ever shortens the data array;
  `data_len` says how many data bytes are meaningful.
-->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>0</dialect>
  <messages>
    <message id="42800" name="DMPC_TRAJECTORY_FRAGMENT">
      <description>One fragment of a DMPC negotiation message (predicted trajectory and consensus sequence of one vehicle at one control step and negotiation round).</description>
      <field type="uint32_t" name="step">Control step index of the sender.</field>
      <field type="uint16_t" name="message_seq">Per-sender message sequence number (wraps at 65536); fragments of one message share it.</field>
      <field type="uint16_t" name="horizon_knots">Number of knots K of the full trajectory (before any decimation).</field>
      <field type="uint8_t" name="vehicle_id">Sender vehicle id (equals the MAVLink system id of the frame).</field>
      <field type="uint8_t" name="negotiation_round">Negotiation round within the control step.</field>
      <field type="uint8_t" name="fragment_index">Index of this fragment, 0-based.</field>
      <field type="uint8_t" name="fragment_count">Number of fragments of the message.</field>
      <field type="uint8_t" name="encoding">Payload encoding: 0 paper (float32), 1 float16, 2 knots (float32 at fewer knots).</field>
      <field type="uint8_t" name="encoding_param">Encoding parameter (knots: number of transmitted knots M; otherwise 0).</field>
      <field type="uint8_t" name="data_len">Number of meaningful bytes in data.</field>
      <field type="uint8_t[240]" name="data">Fragment of the encoded payload.</field>
    </message>
  </messages>
</mavlink>

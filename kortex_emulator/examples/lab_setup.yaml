# An emulator configuration that preloads what a lab keeps on its arm:
#     kortex-emulator --config kortex_emulator/examples/lab_setup.yaml
# Zones, sequences and users are the Kortex messages (ProtectionZone, Sequence, FullUserProfile)
# in protobuf JSON: the API's field names, camelCase or snake_case. Base frame, metres, degrees.
protection_zones:
  - name: camera mast            # a post beside the table, as a cylinder (radius, height)
    isEnabled: true
    shape:
      shapeType: CYLINDER
      origin: {x: 0.10, y: -0.45, z: 0.30}
      dimensions: [0.05, 0.60]
  - name: parts tray             # off until needed
    isEnabled: false
    shape:
      shapeType: RECTANGULAR_PRISM
      origin: {x: 0.35, y: 0.35, z: 0.02}
      dimensions: [0.20, 0.15, 0.04]
sequences:
  - name: open, home, close
    tasks:
      - action: {sendGripperCommand: {mode: GRIPPER_POSITION, gripper: {finger: [{fingerIdentifier: 1, value: 0.0}]}}}
      - action: {executeAction: {identifier: 2}}      # the stored action Home
      - action: {delay: {duration: 1}}
      - action: {sendGripperCommand: {mode: GRIPPER_POSITION, gripper: {finger: [{fingerIdentifier: 1, value: 1.0}]}}}
users:
  - userProfile: {username: operator, firstname: Lab, lastname: Operator}
    password: operator

"""ArduPilot's own ArduCopter (built for SITL) flying the project's world: the firmware
processes (`process`), their JSON physics interface (`json_link`), their radio to the ground
station (`radio`) and the world that serves both in lockstep (sitl/world/firmware_world.py)."""

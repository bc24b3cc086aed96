# Placeholder until the services issue (#3) lands: the services that will run
# here do not exist yet, so there is nothing to compose.
services: {}

openapi: 3.1.0
info:
  title: HBIM Symmetry
  description: 'Symmetry analysis of polygonal towers from point clouds: upload a cloud, follow the job,
    download report.json, model.ifc, scene.usda, scene.usdz and the datasheet; compare two analyses; follow
    a tower''s history.'
  version: 0.1.0
paths:
  /v1/jobs:
    post:
      tags:
      - jobs
      summary: Submit
      description: 'Upload a cloud and queue its analysis. The upload is streamed to disk, size-limited,

        hashed and its format sniffed; the job exists (durably) before this answers 202.

        429 when the key has its uploads in flight or its active jobs already; 507 when the

        server''s disk is nearly full.'
      operationId: submitJob
      security:
      - HTTPBearer: []
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '408':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Request Timeout
        '413':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Request Entity Too Large
        '415':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unsupported Media Type
        '507':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Insufficient Storage
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required:
              - file
              properties:
                file:
                  type: string
                  format: binary
                  description: the point cloud (LAS/LAZ, E57, PLY, PCD, XYZ/TXT/CSV/PTS)
                params:
                  $ref: '#/components/schemas/JobParams'
            encoding:
              params:
                contentType: application/json
    get:
      tags:
      - jobs
      summary: List Jobs
      description: The caller's jobs, newest first.
      operationId: listJobs
      security:
      - HTTPBearer: []
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 200
          minimum: 1
          default: 50
          title: Limit
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000000000
          minimum: 0
          default: 0
          title: Offset
      - name: status
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - succeeded
            - failed
            - cancelled
            type: string
          - type: 'null'
          title: Status
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/jobs/{job_id}:
    get:
      tags:
      - jobs
      summary: Get Job
      description: The job's status, progress, timestamps, error, warnings and artifacts.
      operationId: getJob
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/JobOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
    delete:
      tags:
      - jobs
      summary: Delete Job
      description: 'Cancel the job (stopping its worker) and delete it with its files. 409 while a

        comparison refers to it: delete the comparison first.'
      operationId: deleteJob
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '204':
          description: Successful Response
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '409':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Conflict
  /v1/jobs/{job_id}/events:
    get:
      tags:
      - jobs
      summary: Events
      description: 'The job''s status as server-sent events (event: status), until it ends. 429 when the

        key already holds its streams open.'
      operationId: getJobEvents
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            text/event-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/jobs/{job_id}/artifacts:
    get:
      tags:
      - artifacts
      summary: Artifacts
      description: 'The job''s files (none until it succeeded): name, size, media type, URL.'
      operationId: listArtifacts
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ArtifactList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/jobs/{job_id}/artifacts/{name}:
    get:
      tags:
      - artifacts
      summary: Artifact
      description: 'One artifact: ETag and If-None-Match (weak comparison, ``*``: 304), Range (206; an

        invalid range is ignored, an unsatisfiable one is 416), cacheable (immutable). HTML and SVG

        (but viewer.html) are shown inline with a CSP of styles and data: images only; every other

        file is an attachment.'
      operationId: getArtifact
      security:
      - HTTPBearer: []
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          description: an artifact's name, as listArtifacts gives it (report.json, model.ifc, ...)
          title: Name
        description: an artifact's name, as listArtifacts gives it (report.json, model.ifc, ...)
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            application/octet-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '416':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Requested Range Not Satisfiable
        '206':
          description: Partial Content
        '304':
          description: Not Modified
  /v1/jobs/{job_id}/viewer:
    get:
      tags:
      - artifacts
      summary: Job Viewer
      description: 'The job''s model.ifc in an offline web IFC viewer (walls coloured by a chosen property,

        a click shows an element''s properties and sigmas). 404 until the job has a model.'
      operationId: getViewer
      security:
      - HTTPBearer: []
      parameters:
      - name: job_id
        in: path
        required: true
        schema:
          type: string
          description: 'the job''s id: 32 hexadecimal digits'
          title: Job Id
        description: 'the job''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            text/html:
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/comparisons:
    post:
      tags:
      - comparisons
      summary: Submit
      description: 'Queue the comparison of two of the caller''s analyses with the same N and number of
        segments,

        both with sigmas (uncertainty on) (B - A, with sigmas and 2-sigma flags; the registration of

        the two clouds, M3C2 distances with their LoD95, the changed patches as BCF topics,

        cloud-to-cloud distances; a pair whose walls agree with no rigid motion fails with

        bad_pair). The same request again (same analyses and parameters, one still queued, running

        or succeeded) answers 200 with that comparison instead of computing it twice. The analyses

        may still be queued or running (two fresh uploads): it runs once both have ended. 404: no

        such job; 409: one failed or was cancelled; 422: a bad pair (the reason says why); 429: the

        key''s active jobs are at the limit.'
      operationId: submitComparison
      security:
      - HTTPBearer: []
      requestBody:
        required: true
        content:
          application/json:
            schema:
              $ref: '#/components/schemas/ComparisonIn'
      responses:
        '202':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ComparisonOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '409':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Conflict
        '200':
          description: 'the same comparison exists already (queued, running or succeeded): it is returned'
    get:
      tags:
      - comparisons
      summary: List Comparisons
      description: The caller's comparisons, newest first.
      operationId: listComparisons
      security:
      - HTTPBearer: []
      parameters:
      - name: limit
        in: query
        required: false
        schema:
          type: integer
          maximum: 200
          minimum: 1
          default: 50
          title: Limit
      - name: offset
        in: query
        required: false
        schema:
          type: integer
          maximum: 1000000000
          minimum: 0
          default: 0
          title: Offset
      - name: status
        in: query
        required: false
        schema:
          anyOf:
          - enum:
            - queued
            - running
            - succeeded
            - failed
            - cancelled
            type: string
          - type: 'null'
          title: Status
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ComparisonList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/comparisons/{comparison_id}:
    get:
      tags:
      - comparisons
      summary: Get Comparison
      description: The comparison's status, progress, timestamps, error and files.
      operationId: getComparison
      security:
      - HTTPBearer: []
      parameters:
      - name: comparison_id
        in: path
        required: true
        schema:
          type: string
          description: 'the comparison''s id: 32 hexadecimal digits'
          title: Comparison Id
        description: 'the comparison''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ComparisonOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
    delete:
      tags:
      - comparisons
      summary: Delete Comparison
      description: 'Cancel the comparison (stopping its worker) and delete it with its files; its two

        analyses can be deleted then.'
      operationId: deleteComparison
      security:
      - HTTPBearer: []
      parameters:
      - name: comparison_id
        in: path
        required: true
        schema:
          type: string
          description: 'the comparison''s id: 32 hexadecimal digits'
          title: Comparison Id
        description: 'the comparison''s id: 32 hexadecimal digits'
      responses:
        '204':
          description: Successful Response
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/comparisons/{comparison_id}/events:
    get:
      tags:
      - comparisons
      summary: Events
      description: 'The comparison''s status as server-sent events (event: status), until it ends.'
      operationId: getComparisonEvents
      security:
      - HTTPBearer: []
      parameters:
      - name: comparison_id
        in: path
        required: true
        schema:
          type: string
          description: 'the comparison''s id: 32 hexadecimal digits'
          title: Comparison Id
        description: 'the comparison''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            text/event-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/comparisons/{comparison_id}/artifacts:
    get:
      tags:
      - comparisons
      - artifacts
      summary: Comparison Artifacts
      description: 'The comparison''s files (none until it succeeded): comparison.json, comparison.csv,

        comparison.html, its figures as SVG, m3c2.csv, c2c.csv and changes.bcfzip (BCF 2.1: a topic

        per significant patch on its wall''s GlobalId).'
      operationId: listComparisonArtifacts
      security:
      - HTTPBearer: []
      parameters:
      - name: comparison_id
        in: path
        required: true
        schema:
          type: string
          description: 'the comparison''s id: 32 hexadecimal digits'
          title: Comparison Id
        description: 'the comparison''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ArtifactList'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/comparisons/{comparison_id}/artifacts/{name}:
    get:
      tags:
      - comparisons
      - artifacts
      summary: Comparison Artifact
      description: One file of the comparison, as getArtifact serves a job's.
      operationId: getComparisonArtifact
      security:
      - HTTPBearer: []
      parameters:
      - name: name
        in: path
        required: true
        schema:
          type: string
          description: an artifact's name, as listArtifacts gives it (report.json, model.ifc, ...)
          title: Name
        description: an artifact's name, as listArtifacts gives it (report.json, model.ifc, ...)
      - name: comparison_id
        in: path
        required: true
        schema:
          type: string
          description: 'the comparison''s id: 32 hexadecimal digits'
          title: Comparison Id
        description: 'the comparison''s id: 32 hexadecimal digits'
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema: {}
            application/octet-stream: {}
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '416':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Requested Range Not Satisfiable
        '206':
          description: Partial Content
        '304':
          description: Not Modified
  /v1/towers/{tower_id}/history:
    get:
      tags:
      - towers
      summary: History
      description: 'Every succeeded analysis of the tower by date, each tracked quantity''s values with

        sigmas and changes from the epoch before (flagged beyond 2 sigma).'
      operationId: getTowerHistory
      security:
      - HTTPBearer: []
      parameters:
      - name: tower_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          description: the tower's id (report.tower_id), URL-encoded
          title: Tower Id
        description: the tower's id (report.tower_id), URL-encoded
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HistoryOut'
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
  /v1/towers/{tower_id}/history.html:
    get:
      tags:
      - towers
      summary: History Page
      description: 'The same as a self-contained page with the trend plots and each epoch''s M3C2 map

        (history.html). Drawn once per set of epochs and comparisons and kept on disk (its ETag

        names that set); drawing is bounded (MAX_PAGE_DRAWS at once, one per key: 429 beyond).'
      operationId: getTowerHistoryPage
      security:
      - HTTPBearer: []
      parameters:
      - name: tower_id
        in: path
        required: true
        schema:
          type: string
          minLength: 1
          maxLength: 64
          description: the tower's id (report.tower_id), URL-encoded
          title: Tower Id
        description: the tower's id (report.tower_id), URL-encoded
      responses:
        '200':
          description: Successful Response
          content:
            text/html:
              schema:
                type: string
        '400':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Bad Request
        '401':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unauthorized
        '404':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Not Found
        '422':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          description: Unprocessable Entity
        '429':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Too Many Requests
        '503':
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/html:
              schema:
                $ref: '#/components/schemas/ProblemOut'
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          description: Service Unavailable
        '304':
          description: not modified (If-None-Match)
  /v1/health:
    get:
      tags:
      - service
      summary: Health
      description: 'Liveness: the API process answers; and whether it needs keys (the front page asks).'
      operationId: health
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/HealthOut'
  /v1/ready:
    get:
      tags:
      - service
      summary: Ready
      description: Ready when the job store and the queue answer.
      operationId: ready
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/ReadyOut'
        '503':
          description: Service Unavailable
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
  /metrics:
    get:
      tags:
      - service
      summary: Metrics
      description: 'Prometheus text: jobs by status, queue depth, job durations (a key is needed unless

        HBIM_PUBLIC_METRICS is set).'
      operationId: metrics
      responses:
        '200':
          description: Successful Response
          content:
            text/plain:
              schema:
                type: string
        '401':
          description: Unauthorized
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/plain:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '429':
          description: Too Many Requests
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            text/plain:
              schema:
                $ref: '#/components/schemas/ProblemOut'
      security:
      - HTTPBearer: []
  /v1/parameters:
    get:
      tags:
      - jobs
      summary: Parameters
      description: 'Every parameter of a job (the analysis''s and the exports''): name, kind, default
        (its

        JSON form), unit, help, range in words, choices and bounds; objects with their members. The

        same table as the CLI''s options and the checks of ``params``.'
      operationId: listParameters
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                items:
                  $ref: '#/components/schemas/ParameterOut'
                type: array
                title: Response Listparameters
  /v1/access:
    post:
      tags:
      - jobs
      summary: Create Access
      description: 'A read token for the caller, for links a browser opens where it cannot send the key

        (``?access=TOKEN`` on any GET the key may make), valid for 15 minutes. The key itself never

        goes in a URL.'
      operationId: createAccess
      responses:
        '200':
          description: Successful Response
          content:
            application/json:
              schema:
                $ref: '#/components/schemas/AccessOut'
        '400':
          description: Bad Request
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '401':
          description: Unauthorized
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '404':
          description: Not Found
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '422':
          description: Unprocessable Entity
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '429':
          description: Too Many Requests
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
        '503':
          description: Service Unavailable
          headers:
            Retry-After:
              description: seconds to wait
              schema:
                type: integer
          content:
            application/problem+json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
            application/json:
              schema:
                $ref: '#/components/schemas/ProblemOut'
      security:
      - HTTPBearer: []
components:
  schemas:
    AccessOut:
      properties:
        token:
          type: string
          title: Token
          description: send as ?access=TOKEN on a GET where a header cannot go (a link)
        expires_at:
          type: integer
          title: Expires At
          description: epoch seconds
        ttl_s:
          type: integer
          title: Ttl S
      type: object
      required:
      - token
      - expires_at
      - ttl_s
      title: AccessOut
    ArtifactList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/ArtifactOut'
          type: array
          title: Items
      type: object
      required:
      - items
      title: ArtifactList
    ArtifactOut:
      properties:
        name:
          type: string
          title: Name
        size:
          type: integer
          title: Size
        media_type:
          type: string
          title: Media Type
        url:
          type: string
          title: Url
      type: object
      required:
      - name
      - size
      - media_type
      - url
      title: ArtifactOut
    ComparisonIn:
      properties:
        a:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: A
          description: a finished analysis job's id
          examples:
          - 6f0c2d9a4b1e4c7f8a3d5e6f7a8b9c0d
        b:
          type: string
          pattern: ^[0-9a-f]{32}$
          title: B
          description: a finished analysis job's id
          examples:
          - 6f0c2d9a4b1e4c7f8a3d5e6f7a8b9c0d
        threshold_m:
          type: number
          maximum: 1.0
          exclusiveMinimum: 0.0
          title: Threshold M
          description: cloud-to-cloud distances are truncated here (m)
          default: 0.05
        min_patch_m2:
          type: number
          maximum: 1000.0
          exclusiveMinimum: 0.0
          title: Min Patch M2
          description: a significant M3C2 patch of at least this area (m^2) becomes a BCF topic in changes.bcfzip
          default: 0.5
      additionalProperties: false
      type: object
      required:
      - a
      - b
      title: ComparisonIn
      description: 'Two finished analyses of the caller''s to compare (spec 15): differences B - A.'
    ComparisonList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/ComparisonOut'
          type: array
          title: Items
        total:
          type: integer
          title: Total
        limit:
          type: integer
          title: Limit
        offset:
          type: integer
          title: Offset
      type: object
      required:
      - items
      - total
      - limit
      - offset
      title: ComparisonList
    ComparisonOut:
      properties:
        id:
          type: string
          title: Id
          description: 32 hexadecimal digits
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - failed
          - cancelled
          title: Status
        progress:
          type: number
          title: Progress
        stage:
          anyOf:
          - type: string
          - type: 'null'
          title: Stage
        created_at:
          type: string
          format: date-time
          title: Created At
          examples:
          - '2026-12-12T03:48:54.046Z'
        started_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-12T03:48:54.046Z'
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-12T03:48:54.046Z'
          - type: 'null'
          title: Finished At
        attempts:
          type: integer
          title: Attempts
        a:
          type: string
          title: A
          description: the analysis A (the reference)
        b:
          type: string
          title: B
          description: the analysis B (B - A is reported)
        threshold_m:
          type: number
          title: Threshold M
        min_patch_m2:
          type: number
          title: Min Patch M2
        error:
          anyOf:
          - $ref: '#/components/schemas/JobError'
          - type: 'null'
        artifacts:
          items:
            type: string
          type: array
          title: Artifacts
      type: object
      required:
      - id
      - status
      - progress
      - created_at
      - attempts
      - a
      - b
      - threshold_m
      - min_patch_m2
      - artifacts
      title: ComparisonOut
    HealthOut:
      properties:
        status:
          type: string
          const: ok
          title: Status
        version:
          type: string
          title: Version
        auth:
          type: string
          enum:
          - keys
          - open
          title: Auth
          description: '''keys'' when requests need an API key (what a 401 would say anyway), ''open''
            when they do not'
      type: object
      required:
      - status
      - version
      - auth
      title: HealthOut
    HistoryEpochOut:
      properties:
        job:
          type: string
          title: Job
        date:
          type: string
          format: date-time
          title: Date
          description: the analysis's survey_date, else when it was submitted (UTC)
          examples:
          - '2026-12-12T03:48:54.046Z'
        filename:
          type: string
          title: Filename
        comparable:
          type: boolean
          title: Comparable
          description: the same N and number of segments as the first epoch
        reason:
          anyOf:
          - type: string
          - type: 'null'
          title: Reason
      type: object
      required:
      - job
      - date
      - filename
      - comparable
      title: HistoryEpochOut
    HistoryOut:
      properties:
        tower_id:
          type: string
          title: Tower Id
        significance_sigmas:
          type: number
          title: Significance Sigmas
        epochs:
          items:
            $ref: '#/components/schemas/HistoryEpochOut'
          type: array
          title: Epochs
        series:
          items:
            $ref: '#/components/schemas/HistorySeriesOut'
          type: array
          title: Series
        flagged:
          items:
            type: string
          type: array
          title: Flagged
          description: '''<job> <level> <segment> [<wall label>] <quantity>'' of each change beyond 2
            sigma'
      type: object
      required:
      - tower_id
      - significance_sigmas
      - epochs
      - series
      - flagged
      title: HistoryOut
    HistoryPointOut:
      properties:
        job:
          type: string
          title: Job
        value:
          anyOf:
          - type: number
          - type: 'null'
          title: Value
        sigma:
          anyOf:
          - type: number
          - type: 'null'
          title: Sigma
        change:
          anyOf:
          - type: number
          - type: 'null'
          title: Change
          description: change from the previous comparable epoch
        change_sigma:
          anyOf:
          - type: number
          - type: 'null'
          title: Change Sigma
        significant:
          anyOf:
          - type: boolean
          - type: 'null'
          title: Significant
          description: '|change| > 2 sigma'
      type: object
      required:
      - job
      - value
      - sigma
      title: HistoryPointOut
    HistorySeriesOut:
      properties:
        level:
          type: string
          enum:
          - axis
          - wall
          - transition
          title: Level
        quantity:
          type: string
          title: Quantity
          description: the report key (a transition's components as t_mm[0..2])
        unit:
          type: string
          title: Unit
        segment:
          type: integer
          title: Segment
          description: 1-based segment (a transition's lower one)
        wall:
          anyOf:
          - type: integer
          - type: 'null'
          title: Wall
        label:
          anyOf:
          - type: string
          - type: 'null'
          title: Label
        points:
          items:
            $ref: '#/components/schemas/HistoryPointOut'
          type: array
          title: Points
      type: object
      required:
      - level
      - quantity
      - unit
      - segment
      - points
      title: HistorySeriesOut
    JobError:
      properties:
        code:
          type: string
          title: Code
        message:
          type: string
          title: Message
      type: object
      required:
      - code
      - message
      title: JobError
    JobList:
      properties:
        items:
          items:
            $ref: '#/components/schemas/JobOut'
          type: array
          title: Items
        total:
          type: integer
          title: Total
        limit:
          type: integer
          title: Limit
        offset:
          type: integer
          title: Offset
      type: object
      required:
      - items
      - total
      - limit
      - offset
      title: JobList
    JobOut:
      properties:
        id:
          type: string
          title: Id
          description: 32 hexadecimal digits
        status:
          type: string
          enum:
          - queued
          - running
          - succeeded
          - failed
          - cancelled
          title: Status
        progress:
          type: number
          title: Progress
        stage:
          anyOf:
          - type: string
          - type: 'null'
          title: Stage
        created_at:
          type: string
          format: date-time
          title: Created At
          examples:
          - '2026-12-12T03:48:54.046Z'
        started_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-12T03:48:54.046Z'
          - type: 'null'
          title: Started At
        finished_at:
          anyOf:
          - type: string
            format: date-time
            examples:
            - '2026-12-12T03:48:54.046Z'
          - type: 'null'
          title: Finished At
        attempts:
          type: integer
          title: Attempts
        filename:
          type: string
          title: Filename
        input_size:
          type: integer
          title: Input Size
        input_sha256:
          type: string
          title: Input Sha256
        input_format:
          type: string
          title: Input Format
        params:
          $ref: '#/components/schemas/JobParams'
        error:
          anyOf:
          - $ref: '#/components/schemas/JobError'
          - type: 'null'
        warnings:
          items:
            $ref: '#/components/schemas/JobWarning'
          type: array
          title: Warnings
          description: the report's warnings, once the job succeeded
        artifacts:
          items:
            type: string
          type: array
          title: Artifacts
        peak_rss_mb:
          anyOf:
          - type: number
          - type: 'null'
          title: Peak Rss Mb
          description: peak resident memory of the last run's analysis process (MB)
      type: object
      required:
      - id
      - status
      - progress
      - created_at
      - attempts
      - filename
      - input_size
      - input_sha256
      - input_format
      - params
      - artifacts
      title: JobOut
    JobParams:
      properties:
        n_sides:
          type: integer
          maximum: 64.0
          minimum: 3.0
          title: N Sides
          description: sides N of the regular polygon. Accepts an integer from 3 to 64.
          default: 8
        segment_bounds:
          anyOf:
          - items:
              type: number
            type: array
            minItems: 2
          - type: string
            const: auto
          - type: 'null'
          title: Segment Bounds
          description: heights z0 < z1 < ... < zS splitting the cloud into S segments, or 'auto' (found
            from the walls' steps and changes of inclination). Accepts 'auto' or at least two heights
            (m, the cloud's frame) that increase strictly from bottom to top (comma-separated on the command
            line).
          default: auto
          x-unit: m
        reference_radius:
          anyOf:
          - type: number
            maximum: 1000.0
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Reference Radius
          description: 'circumradius r of the reference prism (Eq. 4); auto: from the segment-1 polygon
            at P''_min, rounded up to 0.5 m. Accepts a number above 0 and at most 1000 (m), or null (auto).'
          x-unit: m
        cardinal_shift:
          type: integer
          maximum: 63.0
          minimum: 0.0
          title: Cardinal Shift
          description: 'cardinal shift c (Eq. 17): the wall whose normal points east; below n_sides. Accepts
            an integer from 0 to 63.'
          default: 0
        voxel_size:
          type: number
          maximum: 1.0
          minimum: 0.0
          title: Voxel Size
          description: voxel subsampling cell, 0 = off. Accepts a number from 0 to 1 (m).
          default: 0.01
          x-unit: m
        ransac_threshold:
          anyOf:
          - type: number
            maximum: 0.5
            minimum: 0.001
          - type: 'null'
          title: Ransac Threshold
          description: 'wall inlier distance; auto: 3x the robust noise, within [0.005, 0.10] m. Accepts
            a number from 0.001 to 0.5 (m), or null (auto).'
          x-unit: m
        section_spacing:
          type: number
          maximum: 10.0
          minimum: 0.01
          title: Section Spacing
          description: vertical spacing of the axis sections (at least 10 per segment). Accepts a number
            from 0.01 to 10 (m).
          default: 0.25
          x-unit: m
        section_thickness:
          type: number
          maximum: 1.0
          minimum: 0.005
          title: Section Thickness
          description: slab thickness of the cross-section axis method. Accepts a number from 0.005 to
            1 (m).
          default: 0.05
          x-unit: m
        seed:
          type: integer
          maximum: 2147483647.0
          minimum: 0.0
          title: Seed
          description: seed of every random step (RANSAC). Accepts an integer from 0 to 2147483647.
          default: 0
        tower_id:
          anyOf:
          - type: string
            maxLength: 64
            minLength: 1
            pattern: ^\S(.{0,62}\S)?$
          - type: 'null'
          title: Tower Id
          description: identity of the tower across analyses (stable IFC GlobalIds, spec 16); default
            '<N>-gon-E<x>-N<y>', the base point rounded to 10 m. Accepts 1-64 printable characters without
            leading or trailing spaces, slashes or invisible ones, or null (derived from N and position).
        roi:
          anyOf:
          - $ref: '#/components/schemas/RoiParams'
          - type: 'null'
          description: region of interest in F0; points outside are dropped first. Accepts an object with
            center, radius, z_min, z_max (each optional), or null (the whole cloud).
        uncertainty:
          type: string
          enum:
          - 'on'
          - 'off'
          title: Uncertainty
          description: compute the standard uncertainties (spec 19). Accepts one of 'on', 'off'.
          default: 'on'
        crs:
          anyOf:
          - type: string
            minLength: 1
            pattern: ^(EPSG:|epsg:)?[0-9]{1,6}$
          - type: 'null'
          title: Crs
          description: 'CRS of the cloud''s coordinates for the IFC''s georeferencing (IfcMapConversion);
            default: the one the input file names. Accepts ''EPSG:NNNN'' (or NNNN) of a projected CRS
            in metres, or null (the input file''s).'
        pset_name:
          type: string
          minLength: 1
          pattern: ^[A-Za-z0-9_-]{1,64}$
          title: Pset Name
          description: 'name of the IFC property set (e.g. HBIM_Symmetry: buildingSMART reserves ''Pset_'').
            Accepts 1-64 ASCII letters, digits, ''_'' or ''-''.'
          default: Pset_HBIMSymmetry
        wall_thickness:
          type: number
          maximum: 10.0
          minimum: 0.01
          title: Wall Thickness
          description: nominal inward thickness of the IFC wall solids (a scan sees the outside only).
            Accepts a number from 0.01 to 10 (m).
          default: 0.5
          x-unit: m
        sensor:
          anyOf:
          - type: string
            maxLength: 64
            minLength: 1
            pattern: ^.{1,64}$
          - type: 'null'
          title: Sensor
          description: sensor label for the IFC (TLS, ALS, ...). Accepts 1-64 printable characters, or
            null (none).
        colour_parameter:
          type: string
          enum:
          - dz_mean_m
          - rms_m
          - rms_pcse_m
          - dl_bot_m
          - dl_top_m
          - dm_bot_m
          - dm_top_m
          - dz_bot_left_m
          - dz_bot_right_m
          - dz_top_left_m
          - dz_top_right_m
          title: Colour Parameter
          description: wall quantity (a length) the walls' colours show in the IFC (with its legend),
            the USD and the viewer page. Accepts one of 'dz_mean_m', 'rms_m', 'rms_pcse_m', 'dl_bot_m',
            'dl_top_m', 'dm_bot_m', 'dm_top_m', 'dz_bot_left_m', 'dz_bot_right_m', 'dz_top_left_m', 'dz_top_right_m'.
          default: dz_mean_m
        survey_date:
          anyOf:
          - type: string
            minLength: 1
            pattern: ^[0-9]{4}-[0-9]{2}-[0-9]{2}([T ][0-9]{2}:[0-9]{2}(:[0-9]{2}(\.[0-9]{1,6})?)?(Z|[+-][0-9]{2}:[0-9]{2})?)?$
          - type: 'null'
          title: Survey Date
          description: 'when the cloud was scanned: the epoch''s date in the tower''s history and on the
            datasheet. Accepts an ISO 8601 date (2026-05-14) or date and time (2026-05-14T10:30Z; no zone:
            UTC), or null (the submission time).'
        datasheet_pdf:
          type: string
          enum:
          - 'on'
          - 'off'
          title: Datasheet Pdf
          description: print datasheet.html to datasheet.pdf with the machine's headless Chromium (skipped
            when there is none). Accepts one of 'on', 'off'.
          default: 'on'
      additionalProperties: false
      type: object
      title: JobParams
      description: 'Analysis and export parameters of a job (spec section 1): one table, service.params.PARAMETERS.'
    JobWarning:
      properties:
        code:
          type: string
          title: Code
        message:
          type: string
          title: Message
        segment:
          anyOf:
          - type: integer
          - type: 'null'
          title: Segment
          description: 1-based segment, or null
        wall:
          anyOf:
          - type: integer
          - type: 'null'
          title: Wall
          description: wall index eta, or null
      type: object
      required:
      - code
      - message
      title: JobWarning
      description: 'A warning of the job''s report (spec 20): something to know about a result.'
    ParameterOut:
      properties:
        name:
          type: string
          title: Name
        kind:
          type: string
          title: Kind
          description: int, number, text, choice, heights, xy or object
        default:
          title: Default
          description: 'the default''s JSON form (null: none; ''auto'' for heights)'
        unit:
          type: string
          title: Unit
        help:
          type: string
          title: Help
        accepts:
          type: string
          title: Accepts
          description: what the parameter accepts, in words
        choices:
          items:
            type: string
          type: array
          title: Choices
          default: []
        low:
          anyOf:
          - type: number
          - type: 'null'
          title: Low
        high:
          anyOf:
          - type: number
          - type: 'null'
          title: High
        nullable:
          type: boolean
          title: Nullable
        none_means:
          type: string
          title: None Means
          default: ''
        group:
          type: string
          title: Group
          description: analysis or export
        members:
          items:
            $ref: '#/components/schemas/ParameterOut'
          type: array
          title: Members
          default: []
      type: object
      required:
      - name
      - kind
      - default
      - unit
      - help
      - accepts
      - nullable
      - group
      title: ParameterOut
      description: 'One parameter of the table (service.params): what a form needs to ask for it.'
    ProblemOut:
      properties:
        type:
          type: string
          title: Type
        title:
          type: string
          title: Title
        status:
          type: integer
          title: Status
        detail:
          type: string
          title: Detail
        code:
          type: string
          title: Code
        instance:
          anyOf:
          - type: string
          - type: 'null'
          title: Instance
        field:
          anyOf:
          - type: string
          - type: 'null'
          title: Field
      type: object
      required:
      - type
      - title
      - status
      - detail
      - code
      title: ProblemOut
    ReadyOut:
      properties:
        status:
          type: string
          const: ready
          title: Status
        store:
          type: boolean
          title: Store
        queue:
          type: boolean
          title: Queue
      type: object
      required:
      - status
      - store
      - queue
      title: ReadyOut
    RoiParams:
      properties:
        center:
          anyOf:
          - items:
              type: number
            type: array
            maxItems: 2
            minItems: 2
          - type: 'null'
          title: Center
          description: centre (x, y) of the region's vertical cylinder, in F0. Accepts [x, y], two numbers
            (m) (x,y on the command line), or null (no cylinder).
          x-unit: m
        radius:
          anyOf:
          - type: number
            exclusiveMinimum: 0.0
          - type: 'null'
          title: Radius
          description: radius of the cylinder (needs center). Accepts a number above 0 (m), or null (no
            cylinder).
          x-unit: m
        z_min:
          anyOf:
          - type: number
          - type: 'null'
          title: Z Min
          description: lowest height kept, in F0. Accepts a number (m), or null (no floor).
          x-unit: m
        z_max:
          anyOf:
          - type: number
          - type: 'null'
          title: Z Max
          description: highest height kept, in F0. Accepts a number (m), or null (no ceiling).
          x-unit: m
      additionalProperties: false
      type: object
      title: RoiParams
      description: region of interest in F0; points outside are dropped first
  securitySchemes:
    HTTPBearer:
      type: http
      description: API key from HBIM_API_KEYS (none when the server runs open)
      scheme: bearer
tags:
- name: jobs
  description: submit a cloud with its parameters, follow the job
- name: artifacts
  description: 'a finished job''s files: report, IFC, IDS, USD, viewer page'
- name: comparisons
  description: compare two finished analyses (TLS vs ALS, two epochs), as a job
- name: towers
  description: 'a tower''s analyses by date: the trend of its lean, offsets and edges'
- name: service
  description: health, readiness and metrics
